"""Campaigns: thousands of simulated flights of one campaign file, in-process, on numpy
arrays (docs/design.md §14). spec -> cases -> batch (the plant: sim_vehicle.fleet) -> run
(local processes or Ray) -> results; replay flies one case alone with its MCAP log."""
