"""The compile cache: numba's cache keyed by the core's sources, filled safely."""
