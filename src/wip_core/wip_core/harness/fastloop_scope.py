"""What the compiled code covers, and whether to interpret the loop: no numba here.

The compiled loop (harness.fastloop) and the batches over compiled code (the Monte Carlo
engine over that loop, the dwell-time law's reduced model) each cover part of what the
parameters allow; this module says which. wip-simulate decides before the core is imported,
since numba compiles or interprets a function when its module is imported.
"""
from __future__ import annotations

from wip_core import params
from wip_core.sensing.noise_codes import SENSOR_CODES
OBSERVER_EXACT = 0
OBSERVER_INVERSION = 1
OBSERVER_SMALL_ANGLE = 2
OBSERVERS = {"exact": OBSERVER_EXACT, "inversion": OBSERVER_INVERSION,
             "small_angle": OBSERVER_SMALL_ANGLE}
BATCH_OBSERVERS = ("exact", "inversion")     # those the compiled batches cover (check_batch)
SOFT_SURFACE_MODELS = ("paper", "no_beta_dot_sq")   # the models with the stick-slip layer
# Measured here (docs/measurements.md, "Start-up and discovery"): the interpreter runs an RK4
# substep of the loop in about 40 us; loading the compiled loop into a fresh process (numba's
# target set-up and the cached code) takes about 0.7 s. Up to this many substeps the
# interpreter finishes first, in at most about 0.4 s.
INTERPRET_UP_TO_SUBSTEPS = 10_000


def uncovered(cfg: params.Config) -> str | None:
    """Return why the compiled loop does not run cfg (closed_loop does), or None."""
    cfg = params.config(cfg)
    if cfg.sensors.timing != "synchronous":
        return "sensors.timing = 'drivers'"
    if cfg.sensors.model not in SENSOR_CODES:
        return f"sensors.model = {cfg.sensors.model!r}"
    if cfg.observer.method not in OBSERVERS:
        return f"observer.method = {cfg.observer.method!r}"
    return None


def check_batch(cfg: params.Config, where: str) -> None:
    """Refuse, naming the parameter, what a compiled batch does not reproduce.

    where ("in the Monte Carlo", "for the dwell law") ends each message. The batches study the
    dwell layer, so the model must have the soft surface's friction; the sensors are those with
    a noise code, the observer one of BATCH_OBSERVERS; encoder slip is the constant ratio
    only, without intervals.
    """
    cfg = params.config(cfg)
    if cfg.model not in SOFT_SURFACE_MODELS:
        models = " or ".join(repr(m) for m in SOFT_SURFACE_MODELS)
        raise params.ParameterError("model", cfg.model, f"{models} {where} (the dwell layer "
                                    "needs the soft-surface friction)")
    if cfg.sensors.model not in SENSOR_CODES:
        raise params.ParameterError("sensors.model", cfg.sensors.model,
                                    f"one of {sorted(SENSOR_CODES)} {where}")
    if cfg.observer.method not in BATCH_OBSERVERS:
        raise params.ParameterError("observer.method", cfg.observer.method,
                                    f"one of {sorted(BATCH_OBSERVERS)} {where}")
    if cfg.sensors.encoder.slip_ratio != 0.0 and cfg.sensors.encoder.slip_intervals:
        raise params.ParameterError("sensors.encoder.slip_intervals",
                                    cfg.sensors.encoder.slip_intervals, f"[] {where}")


def interpret_quicker(cfg: params.Config, duration: float) -> bool:
    """Return True if interpreting the loop of cfg over duration beats loading it compiled."""
    cfg = params.config(cfg)
    periods = round(duration / cfg.dt)
    return uncovered(cfg) is None and periods * cfg.substeps <= \
        INTERPRET_UP_TO_SUBSTEPS
