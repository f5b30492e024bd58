"""The sensor-noise models the compiled code reproduces, with their codes; no numba here.

One table for the compiled closed loop (harness.fastloop), the Monte Carlo engine over it and
the dwell-time law's reduced model (analysis.dwell_law), each of which takes the code.
"""
SENSOR_IDEAL = 0
SENSOR_RELATIVE = 1          # the caption's channels (a2, gyro, encoder rate)
SENSOR_ADDITIVE = 2
SENSOR_RELATIVE_ALL = 3      # every channel
SENSOR_CODES = {"ideal": SENSOR_IDEAL, "paper_relative": SENSOR_RELATIVE,
                "paper_relative_all": SENSOR_RELATIVE_ALL, "paper_additive": SENSOR_ADDITIVE}
