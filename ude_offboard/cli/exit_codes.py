"""The exit codes of every command (docs/design.md §7)."""

EXIT_OK = 0  # the flight, check or conversion succeeded
EXIT_FAILED = 1  # a check failed (analyze, replay, experiment), or a log could not be read
EXIT_USAGE = 2  # usage or config error
EXIT_LINK = 3  # link error: no vehicle, or the link could not be opened
EXIT_FLIGHT_FAILED = 4  # the flight's verdict is "failed" (flight/verdict.py)
