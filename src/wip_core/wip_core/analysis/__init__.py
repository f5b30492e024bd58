"""Analysis: dwell statistics and the dwell-time law."""
