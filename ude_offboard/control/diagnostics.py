"""The steps a law keeps for its diagnostic estimates, which are computed when read.

The disturbance estimates of eqs (11) and (30) that the UDE laws report (`PositionUde.d_xi_hat`,
`AttitudeUde.d_q_hat`, in `CascadeState` for the log) are filters that no command depends on.
`update` keeps the inputs of each step's filter update; reading an estimate runs the filter
over the steps kept since it was last read, in order and with the same arithmetic, and
empties the history. A reader after every step (the flight log, the replays, a campaign's
recorded flights) gets the values of a filter updated in every step, bit for bit; a caller
that never reads them (a campaign's batch, `benchmarks/step_time.py`, the simulated
vehicle's onboard attitude law) never runs it (docs/design.md §3.5).

A law keeps at most HISTORY steps: the step that fills the history runs the filter over
it, so a caller that never reads pays the filter's cost in one step of every HISTORY (about
0.2 ms at 64 steps) instead of a little in each, and its estimates too are exact whenever it
reads them (keeping every step would grow without bound).
"""

from __future__ import annotations

HISTORY = 64  # steps (0.32 s at 200 Hz)


def history() -> list:
    """An empty history."""
    return []
