"""PID node of the WIP suite.

The paper's discrete PID on the estimate, publishing the effort command at the control period,
with a watchdog.
"""
