"""The headless closed loop compiled whole: plant, sensors, observer, integral and PID.

``run`` is closed_loop's synchronous loop (harness.loop) in one numba function, for what it
covers (``uncovered`` says what it does not):

* plant: every model and surface, the stick-slip kernel (kernel.advance), torque held one
  period, the fall test of Plant.fallen;
* sensors (sensors.timing 'synchronous'): 'ideal', 'paper_relative', 'paper_relative_all',
  'paper_additive', either accelerometer definition, the counted encoder angle with encoder
  slip intervals, as SensorSuite.read;
* observer: 'exact' (the true state), 'inversion' (InversionObserver: the same compiled
  root search, the stick-layer clipping and breakaway branches) or 'small_angle'
  (SmallAngleObserver's formulas), the observer's integral A ('trapezoid' or 'formula'),
  a rejected estimate holding the last torque;
* the PID (DiscretePID): the trapezoid integral of the estimated alpha, the torque limit.

The noise is either handed over pre-drawn (``noise``: row k holds sample k's five draws in
the order gyro, accel_0, accel_1, encoder angle, encoder rate; wip-simulate fills it from
numpy's PCG64 Generator seeded with 'seed', as SensorSuite draws) or drawn inside from
numba's MT19937 seeded with ``seed`` (the Monte Carlo engine, one stream per trajectory).

Each period's steps (plant_sample, read_sensors, estimate, pid_torque, write_row, advance)
are functions of their own, compiled inline="always" into run: called as separate
functions they cost run about 10 % (5 % inlined; benchmark beside the unsplit loop, 2026-12-25).
The steps hold no arithmetic of their own: they call what the objects of closed_loop call
(kernel.accelerations and advance, model.is_fallen, sensors.paper_errors and encoder_count,
the observers' gyro_seed,
contact_hypothesis and integral_step, inversion_algebra.invert, small_angle.solve,
pid.pid_step), compiled here where those are plain functions. Each part is described once, and
the two loops differ only in how they drive the parts: objects and the fusion front end for
every configuration, arrays for what fastloop_scope covers.

``run.py_func`` (or NUMBA_DISABLE_JIT=1) is the same loop run by the interpreter.
test_fastloop.py checks the rows against closed_loop's bit for bit.
"""
from __future__ import annotations

import math

import numpy as np

from wip_core.dynamics import kernel
from wip_core import params
from wip_core.analysis.dwell import dwell_update
from .fastloop_scope import OBSERVER_EXACT, OBSERVER_INVERSION, OBSERVERS, uncovered
from wip_core.sensing.noise_codes import SENSOR_IDEAL, SENSOR_CODES
from wip_core.control import pid
from wip_core.estimation import base as estimation_base, inversion_algebra, small_angle
from .loop import COLUMNS
from wip_core.dynamics.model import MODEL_CODES, Plant, is_fallen, surface_arrays
from wip_core.sensing import sensors
from wip_core.sensing.sensors import _slip_intervals, accel_code, accel_reading, surface_dz

from wip_core.compiled.jit import njit

RNG_GIVEN, RNG_MT19937 = 0, 1

# The float settings vector.
(DT, K1, K2, K3, UMAX, FALL, ZETA, RHO, NU, GAMMA, BOUND, DMOUNT, SLIP_RATIO, STICK, RHO2,
 A0, ALPHA0, ALPHA_DOT0, BETA0, BETA_DOT0) = range(20)
NFLOAT = 20
# The integer settings vector.
NSUB, MODEL, ZKIND, SENSOR, DEFN, OBSERVER, FORMULA, STRICT, RNG = range(9)
NINT = 9
# info: rows written, periods advanced, fallen, rejected estimates, status, wheel stops,
# breakaways, chattering-guard steps, contact-mode changes, the final contact mode.
(I_ROWS, I_PERIODS, I_FALLEN, I_REJECTED, I_STATUS, I_STOPS, I_BREAKAWAYS, I_GUARD, I_EVENTS,
 I_MODE) = range(10)
NINFO = 10
# status: the loop ran to its end (or the fall); or, with STRICT, it stopped at a sample
# closed_loop treats otherwise (a non-finite reading reaches the fusion front end, which then
# holds older values; a non-finite PID input or torque raises there).
OK, UNCOVERED = 0, 1
NCOL = len(COLUMNS)
INT_COLUMNS = tuple(COLUMNS.index(c) for c in ("contact", "obs_valid", "slip", "slip_injected"))


# The parts' own arithmetic, plain functions of their modules (what Plant, SensorSuite, the
# observers and DiscretePID run interpreted), compiled into the loop: one description of each.
_paper_errors = njit(cache=True, inline="always")(sensors.paper_errors)
_gyro_seed = njit(cache=True, inline="always")(estimation_base.gyro_seed)
_contact_hypothesis = njit(cache=True, inline="always")(estimation_base.contact_hypothesis)
_integral_step = njit(cache=True, inline="always")(estimation_base.integral_step)
_pid_step = njit(cache=True, inline="always")(pid.pid_step)
_is_fallen = njit(cache=True, inline="always")(is_fallen)
_encoder_count = njit(cache=True, inline="always")(sensors.encoder_count)


# The observer's last accepted estimate (ReadingObserver), in an array the steps update.
(O_HAVE, O_T, O_ALPHA, O_ALPHA_DOT, O_A, O_U, O_BETA, O_BETA_DOT) = range(8)
# The PID's state (DiscretePID): the integral, the last alpha (NaN: none yet).
C_A, C_ALPHA_PREV = range(2)
# The encoder's state: the counted angle, beta at the last sample.
E_COUNTED, E_BETA_PREV = range(2)


@njit(cache=True, inline="always")
def plant_sample(y, mode, u_held, model, zeta, rho, nu, gamma, zkind, zpar):
    """Plant.sample: (alpha'', beta'', the surface height z) at state y under u_held."""
    z = kernel.surface_z(y[3], zkind, zpar)
    add, bdd = kernel.accelerations(mode, y[1], y[2], y[4], u_held, model, zeta, rho, nu, gamma,
                                    z)
    return add, bdd, z


@njit(cache=True, inline="always")
def read_sensors(i, t, y, add, bdd, z, fp, ip, zpar, slips, noise, enc):
    """SensorSuite.read: (gyro, a0, a1, angle, beta' measured, slipping) of sample i at t.

    enc: the encoder's state (E_*), advanced; the errors pre-drawn (noise row i) or drawn
    from numba's MT19937 (ip[RNG]), five per sample in the order of the module docstring.
    """
    rho, gamma, dmount = fp[RHO], fp[GAMMA], fp[DMOUNT]
    slip_ratio, bound = fp[SLIP_RATIO], fp[BOUND]
    zkind, skind, defn = ip[ZKIND], ip[SENSOR], ip[DEFN]
    zb = surface_dz(y[3], zkind, zpar)
    acc0, acc1 = accel_reading(defn, y[1], y[2], y[4], add, bdd, z, zb, rho, gamma, dmount)
    slipping = False
    if slip_ratio != 0.0:
        for q in range(slips.shape[0]):
            if slips[q, 0] <= t < slips[q, 1]:
                slipping = True
                break
    kf = 1.0 + slip_ratio if slipping else 1.0
    enc[E_COUNTED] = _encoder_count(i == 0, enc[E_COUNTED], enc[E_BETA_PREV], y[3], kf)
    enc[E_BETA_PREV] = y[3]
    counted = enc[E_COUNTED]
    rate = kf * y[4]
    gyro, a0, a1, angle, b1 = y[2], acc0, acc1, counted, rate
    if skind != SENSOR_IDEAL:
        if ip[RNG] == RNG_MT19937:
            e0 = np.random.uniform(-bound, bound)
            e1 = np.random.uniform(-bound, bound)
            e2 = np.random.uniform(-bound, bound)
            e3 = np.random.uniform(-bound, bound)
            e4 = np.random.uniform(-bound, bound)
        else:
            e0, e1, e2, e3, e4 = (noise[i, 0], noise[i, 1], noise[i, 2], noise[i, 3],
                                  noise[i, 4])
        gyro, a0, a1, angle, b1 = _paper_errors(skind, defn, gamma, y[2], acc0, acc1, counted,
                                                rate, e0, e1, e2, e3, e4)
    return gyro, a0, a1, angle, b1, slipping


@njit(cache=True, inline="always")
def estimate(t, gyro, a0, a1, angle, b1, fp, ip, zpar, par, obs):
    """Estimate from one reading with the 'inversion' or 'small_angle' observer: (valid, stop).

    obs: the last accepted estimate (O_*), replaced by this one when valid (ReadingObserver
    .accept, with the observer's integral A). A non-finite reading is invalid, or with STRICT
    the loop's end.
    """
    if not (math.isfinite(gyro) and math.isfinite(a0) and math.isfinite(a1)
            and math.isfinite(angle) and math.isfinite(b1)):
        return False, ip[STRICT] != 0
    nu = fp[NU]
    zkind = ip[ZKIND]
    hyp = _contact_hypothesis(nu, fp[STICK], b1)
    have, o_t, o_alpha, o_alpha_dot = obs[O_HAVE] != 0.0, obs[O_T], obs[O_ALPHA], obs[O_ALPHA_DOT]
    seed_alpha = _gyro_seed(o_t, o_alpha, o_alpha_dot, t, gyro) if have else o_alpha
    if ip[OBSERVER] == OBSERVER_INVERSION:
        par[inversion_algebra.A1] = gyro
        par[inversion_algebra.ACC0] = a0
        par[inversion_algebra.ACC1] = a1
        par[inversion_algebra.B1] = b1
        par[inversion_algebra.Z] = kernel.surface_z(angle, zkind, zpar)
        par[inversion_algebra.ZB] = surface_dz(angle, zkind, zpar)
        st, alpha_hat, u_hat, _contact, _note = inversion_algebra.invert(hyp, seed_alpha, nu, par)
        valid = st == inversion_algebra.OK and math.isfinite(u_hat)
    else:
        alpha_hat, u_hat, _contact, _clipped = small_angle.solve(
            hyp, a0, a1, fp[ZETA], fp[RHO], fp[RHO2], nu, fp[GAMMA])
        valid = math.isfinite(alpha_hat) and math.isfinite(u_hat)
    if valid:
        A_new = obs[O_A]
        if have:
            A_new = _integral_step(ip[FORMULA] != 0, fp[K1], fp[K2], fp[K3], o_t, o_alpha,
                                   o_alpha_dot, obs[O_A], t, alpha_hat, u_hat)
        obs[O_HAVE], obs[O_T], obs[O_ALPHA], obs[O_ALPHA_DOT] = 1.0, t, alpha_hat, gyro
        obs[O_A], obs[O_U], obs[O_BETA], obs[O_BETA_DOT] = A_new, u_hat, angle, b1
    return valid, False


@njit(cache=True, inline="always")
def pid_torque(e_alpha, e_alpha_dot, fp, ctrl):
    """DiscretePID.update on a valid estimate: the torque; ctrl (C_*) advanced."""
    u, ctrl[C_A] = _pid_step(fp[K1], fp[K2], fp[K3], fp[DT], fp[UMAX], ctrl[C_A],
                             ctrl[C_ALPHA_PREV], e_alpha, e_alpha_dot)
    ctrl[C_ALPHA_PREV] = e_alpha
    return u


@njit(cache=True, inline="always")
def write_row(r, t, y, u, mode, est, a_ctrl, valid, u_held, reading, slipping):
    """Write one row of COLUMNS into r.

    est: the estimate (alpha, alpha', u, A, beta, beta'); reading: the five channels (gyro,
    a0, a1, angle, beta').
    """
    r[0], r[1], r[2], r[3], r[4], r[5] = t, y[0], y[1], y[2], y[3], y[4]
    r[6], r[7], r[8], r[9], r[10], r[11] = u, mode, est[0], est[1], a_ctrl, est[2]
    r[12], r[13], r[14], r[15], r[16], r[17] = (est[3], est[4], est[5],
                                                1.0 if valid else 0.0, math.nan, u_held)
    r[18], r[19], r[20], r[21], r[22] = reading[0], reading[1], reading[2], reading[3], reading[4]
    r[23], r[24], r[25] = 0.0, math.nan, 1.0 if slipping else 0.0


@njit(cache=True, inline="always")
def advance(y, mode, i, t, u, fp, ip, zpar, work, counts, elog, events, nev):
    """Plant.advance over one period under u: (the new contact mode, events logged so far).

    The contact-mode changes go to events while it has room (info[I_EVENTS] counts all).
    """
    zeta, rho, nu, gamma = fp[ZETA], fp[RHO], fp[NU], fp[GAMMA]
    zkind = ip[ZKIND]
    if i == 0 and y[4] == 0.0 and nu > 0.0:
        mode = kernel.mode_at_rest(y, u, zeta, rho, nu, gamma, zkind, zpar)
    counts[3] = 0
    mode = kernel.advance(y, mode, t, u, fp[DT], ip[NSUB], ip[MODEL], zeta, rho, nu, gamma,
                          zkind, zpar, work, counts, elog)
    k = min(counts[3], 64)
    cap = events.shape[0]
    for j in range(k):
        if nev + j < cap:
            events[nev + j, 0] = elog[j, 0]
            events[nev + j, 1] = elog[j, 1]
    return mode, nev + k


@njit(cache=True)
def inversion_par(fp, ip):
    """Return the inversion's parameter vector (inversion_algebra's indices) of the settings."""
    par = np.zeros(inversion_algebra.NPAR)
    par[inversion_algebra.DEFN] = ip[DEFN]
    par[inversion_algebra.MODEL] = ip[MODEL]
    par[inversion_algebra.ZETA] = fp[ZETA]
    par[inversion_algebra.RHO] = fp[RHO]
    par[inversion_algebra.NU] = fp[NU]
    par[inversion_algebra.GAMMA] = fp[GAMMA]
    par[inversion_algebra.DMOUNT] = fp[DMOUNT]
    return par


@njit(cache=True)
def run(y, n_periods, fp, ip, zpar, slips, noise, seed, widths, lmax, sums_t, cnts_t, hist_t,
        sums_o, cnts_o, hist_o, rows, events, info):
    """Run the closed loop from state y (advanced in place) for n_periods periods.

    fp, ip: the settings vectors (fastloop.settings); zpar: the surface; slips: (m, 2)
    encoder slip intervals; noise: (n_periods + 1, 5) pre-drawn errors (ip[RNG] =
    RNG_GIVEN) or unused. Outputs, each skipped when empty: rows (n_periods + 1, COLUMNS),
    events (the contact-mode changes (t, new mode), as Plant.events; info[I_EVENTS] counts
    them all), and the dwell visits of |beta'| and of the encoder rate per layer width (as
    dwell.dwell_update). info: see I_*.

    Each period: plant_sample, read_sensors, the observer (the true state, or estimate),
    pid_torque (a rejected estimate holds the last torque), write_row, the dwell visits, the
    fall test, advance.
    """
    dt, fall = fp[DT], fp[FALL]
    zeta, rho, nu, gamma = fp[ZETA], fp[RHO], fp[NU], fp[GAMMA]
    model, zkind, okind, strict = ip[MODEL], ip[ZKIND], ip[OBSERVER], ip[STRICT] != 0
    if ip[RNG] == RNG_MT19937:
        np.random.seed(seed)
    record = rows.shape[0] > 0
    nw = widths.shape[0]
    run_t = np.zeros(nw, np.int64)
    run_o = np.zeros(nw, np.int64)
    cens_t = np.zeros(nw, np.bool_)
    cens_o = np.zeros(nw, np.bool_)
    work = np.empty((2, 5))
    counts = np.zeros(4, np.int64)
    elog = np.zeros((64, 2))
    par = inversion_par(fp, ip)
    enc = np.zeros(2)
    obs = np.array([0.0, 0.0, fp[ALPHA0], fp[ALPHA_DOT0], fp[A0], 0.0, fp[BETA0], fp[BETA_DOT0]])
    ctrl = np.array([fp[A0], math.nan])
    est = np.empty(6)
    reading = np.empty(5)
    u_held = 0.0                     # Plant.u: no torque before the first command
    mode = kernel.initial_mode(y, u_held, zeta, rho, nu, gamma, zkind, zpar)
    rejected = fallen = periods = nrows = nev = 0
    status = OK
    for i in range(n_periods + 1):
        t = i * dt
        add, bdd, z = plant_sample(y, mode, u_held, model, zeta, rho, nu, gamma, zkind, zpar)
        gyro, a0, a1, angle, b1, slipping = read_sensors(i, t, y, add, bdd, z, fp, ip, zpar,
                                                         slips, noise, enc)
        valid = True
        if okind == OBSERVER_EXACT:
            est[0], est[1], est[2], est[3], est[4], est[5] = y[1], y[2], u_held, y[0], y[3], y[4]
        else:
            valid, stop = estimate(t, gyro, a0, a1, angle, b1, fp, ip, zpar, par, obs)
            if stop:
                status = UNCOVERED
                break
            est[0], est[1], est[2], est[3], est[4], est[5] = (obs[O_ALPHA], obs[O_ALPHA_DOT],
                                                              obs[O_U], obs[O_A], obs[O_BETA],
                                                              obs[O_BETA_DOT])
        if valid:
            if strict and not (math.isfinite(est[0]) and math.isfinite(est[1])):
                status = UNCOVERED
                break
            u = pid_torque(est[0], est[1], fp, ctrl)
        else:
            rejected += 1
            u = u_held
        if record:
            reading[0], reading[1], reading[2], reading[3], reading[4] = gyro, a0, a1, angle, b1
            write_row(rows[i], t, y, u, mode, est, ctrl[C_A], valid, u_held, reading, slipping)
        nrows = i + 1
        dwell_update(y[4], i, widths, run_t, cens_t, sums_t, cnts_t, hist_t, lmax)
        dwell_update(b1, i, widths, run_o, cens_o, sums_o, cnts_o, hist_o, lmax)
        if _is_fallen(y[0], y[1], y[2], y[3], y[4], fall):
            fallen = 1
            break
        if i == n_periods:
            break
        if strict and not math.isfinite(u):
            status = UNCOVERED
            break
        mode, nev = advance(y, mode, i, t, u, fp, ip, zpar, work, counts, elog, events, nev)
        u_held = u
        periods += 1
    info[I_ROWS] = nrows
    info[I_PERIODS] = periods
    info[I_FALLEN] = fallen
    info[I_REJECTED] = rejected
    info[I_STATUS] = status
    info[I_STOPS] = counts[0]
    info[I_BREAKAWAYS] = counts[1]
    info[I_GUARD] = counts[2]
    info[I_EVENTS] = nev
    info[I_MODE] = mode


# -- the Python side ----------------------------------------------------------------------------

def settings(cfg: params.Config) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return run's (fp, ip, zpar, slips) for the validated parameters cfg."""
    cfg = params.config(cfg)
    zkind, zpar = surface_arrays(cfg)
    fp = np.zeros(NFLOAT)
    fp[DT], fp[K1], fp[K2], fp[K3] = cfg.dt, cfg.k1, cfg.k2, cfg.k3
    fp[UMAX], fp[FALL] = cfg.torque_limit, cfg.fall_limit
    fp[ZETA], fp[RHO], fp[GAMMA] = cfg.zeta, cfg.rho, cfg.gamma
    fp[NU] = 0.0 if cfg.hard else cfg.nu
    fp[BOUND], fp[DMOUNT] = cfg.sensors.error_bound, cfg.sensors.mount_distance
    fp[SLIP_RATIO], fp[STICK] = cfg.sensors.encoder.slip_ratio, cfg.observer.stick_threshold
    fp[RHO2] = cfg.rho ** 2
    fp[A0], fp[ALPHA0], fp[ALPHA_DOT0] = cfg.initial.A, cfg.initial.alpha, cfg.initial.alpha_dot
    fp[BETA0], fp[BETA_DOT0] = cfg.initial.beta, cfg.initial.beta_dot
    ip = np.zeros(NINT, np.int64)
    ip[NSUB] = cfg.substeps
    ip[MODEL], ip[ZKIND] = MODEL_CODES[cfg.model], zkind
    ip[SENSOR], ip[DEFN] = SENSOR_CODES[cfg.sensors.model], accel_code(cfg)
    ip[OBSERVER] = OBSERVERS[cfg.observer.method]
    ip[FORMULA] = cfg.observer.integral == "formula"
    slips = np.array(_slip_intervals(cfg), dtype=float).reshape(-1, 2)
    return fp, ip, zpar, slips


def initial_state(cfg: params.Config) -> np.ndarray:
    cfg = params.config(cfg)
    return np.array([cfg.initial.A, cfg.initial.alpha, cfg.initial.alpha_dot,
                     cfg.initial.beta, cfg.initial.beta_dot], dtype=float)


NO_WIDTHS = np.zeros(0)
NO_COUNTS = np.zeros(0, np.int64)
NO_HIST = np.zeros((0, 1), np.int64)


class TableResult:
    """closed_loop's Result as arrays: table (rows x COLUMNS, floats), plant, fallen."""

    def __init__(self, table: np.ndarray, plant: Plant, fallen: bool, rejected: int):
        self.table = table
        self.plant = plant
        self.fallen = fallen
        self.rejected = rejected

    @property
    def rows(self) -> list[tuple]:
        """Return the rows as closed_loop gives them (ints in the integer columns)."""
        cols = [self.table[:, j].tolist() for j in range(self.table.shape[1])]
        for j in INT_COLUMNS:
            cols[j] = [int(v) for v in cols[j]]
        return list(zip(*cols))


def simulate(cfg: params.Config, duration: float, jit: bool = True) -> TableResult | None:
    """closed_loop(cfg, duration) compiled (jit False: run's Python source).

    None where this run leaves what the compiled loop covers (``uncovered``, and the STRICT
    stops): closed_loop is then the path.
    """
    cfg = params.config(cfg)
    if uncovered(cfg) is not None:
        return None
    fp, ip, zpar, slips = settings(cfg)
    ip[STRICT] = 1
    ip[RNG] = RNG_GIVEN
    n = int(round(duration / cfg.dt))
    if ip[SENSOR] == SENSOR_IDEAL:
        noise = np.zeros((0, 5))
    else:
        # SensorSuite draws five errors per synchronous reading from this Generator, in order.
        rng = np.random.default_rng(cfg.seed)
        b = cfg.sensors.error_bound
        noise = rng.uniform(-b, b, size=(n + 1, 5))
    fn = run if jit else getattr(run, "py_func", run)
    cap = 64
    while True:
        y = initial_state(cfg)
        table = np.empty((n + 1, len(COLUMNS)))
        events = np.empty((cap, 2))
        info = np.zeros(NINFO, np.int64)
        fn(y, n, fp, ip, zpar, slips, noise, 0, NO_WIDTHS, 0, NO_COUNTS, NO_COUNTS, NO_HIST,
           NO_COUNTS, NO_COUNTS, NO_HIST, table, events, info)
        if info[I_STATUS] != OK:
            return None
        if info[I_EVENTS] <= cap:
            break
        cap = int(info[I_EVENTS])      # rare: run again with room for every event
    plant = Plant(cfg)
    plant.y[:] = y
    plant.periods = int(info[I_PERIODS])
    plant.t = plant.periods * plant.dt
    plant.mode = int(info[I_MODE])
    rows = int(info[I_ROWS])
    plant.u = float(table[rows - 1, COLUMNS.index("u_held")])
    plant.counts[:3] = info[I_STOPS:I_GUARD + 1]
    plant.events = [(float(t), int(m)) for t, m in events[:int(info[I_EVENTS])]]
    return TableResult(table[:rows], plant, bool(info[I_FALLEN]), int(info[I_REJECTED]))
