"""Recording, replay, dwell analysis and Monte Carlo for the WIP suite."""
