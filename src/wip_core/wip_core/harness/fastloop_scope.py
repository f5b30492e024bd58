"""What the compiled loop (harness.fastloop) covers, and whether to interpret it: no numba here.

wip-simulate decides before the core is imported, since numba compiles or interprets a
function when its module is imported.
"""
from __future__ import annotations

from wip_core import params
from wip_core.sensing.noise_codes import SENSOR_MODELS
OBSERVER_EXACT = 0
OBSERVER_INVERSION = 1
OBSERVER_SMALL_ANGLE = 2
OBSERVERS = {"exact": OBSERVER_EXACT, "inversion": OBSERVER_INVERSION,
             "small_angle": OBSERVER_SMALL_ANGLE}
BATCH_OBSERVERS = ("exact", "inversion")     # those the Monte Carlo engine compiles
# Measured here (docs/measurements.md, "Start-up and discovery"): the interpreter runs an RK4
# substep of the loop in about 40 us; loading the compiled loop into a fresh process (numba's
# target set-up and the cached code) takes about 0.7 s. Up to this many substeps the
# interpreter finishes first, in at most about 0.4 s.
INTERPRET_UP_TO_SUBSTEPS = 10_000


def uncovered(p: dict) -> str | None:
    """Return why the compiled loop does not run p (closed_loop does), or None."""
    if p["sensors.timing"] != "synchronous":
        return "sensors.timing = 'drivers'"
    if p["sensors.model"] not in SENSOR_MODELS:
        return f"sensors.model = {p['sensors.model']!r}"
    if p["observer.method"] not in OBSERVERS:
        return f"observer.method = {p['observer.method']!r}"
    return None


def interpret_quicker(p: dict, duration: float) -> bool:
    """Return True if interpreting the loop of p over duration beats loading it compiled."""
    periods = round(duration / p["dt"])
    return uncovered(p) is None and periods * params.substeps(p["dt"], p["h"]) <= \
        INTERPRET_UP_TO_SUBSTEPS
