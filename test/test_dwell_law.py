"""The dwell-time law (analysis.dwell_law): its closed forms, their limits, and the reduced
model against the Monte Carlo engine (docs/analysis.md, "The dwell-time law")."""
import copy
import csv
import json
import math

import numpy as np
import pytest
import sympy as sp

from wip_core.analysis import dwell
from wip_core.analysis import dwell_law
from wip_core import params
from wip_core.dynamics.model import Plant, a_plus, branch_beta_ddot
from wip_core.control.pid import DiscretePID
from wip_core.sensing.noise_codes import SENSOR_CODES

from conftest import CONFIG

try:                                          # the observers were moved into a package
    from wip_core.estimation.small_angle import small_angle
except ImportError:                           # pragma: no cover - the older layout
    from wip_core.observer import small_angle

NEAR = ["initial.beta_dot=0.05"]              # reaches the layer near t = 50


# --- the linearisation, symbolically -------------------------------------------------------

def _symbolic_linearisation(with_beta_sq: bool):
    al, ad, bd, u, sig, zeta, rho, nu, gam = sp.symbols("alpha ad bd u sigma zeta rho nu gamma")
    A2, B2 = sp.symbols("A2 B2")
    s, c = sp.sin(al), sp.cos(al)                      # level ground: z = 0
    r1 = gam * sp.sin(al) - 2 * rho * u / zeta - (rho * s * bd ** 2 if with_beta_sq else 0)
    r2 = zeta * ad ** 2 * s + 2 * u / rho - nu * sig
    sol = sp.solve([A2 + rho * c * B2 - r1, zeta * c * A2 + (zeta + 2) * rho * B2 - r2], [A2, B2])
    at0 = {al: 0, ad: 0}
    out = {}
    for name, e in (("alpha", sol[A2]), ("beta", sol[B2])):
        d_al = sp.diff(e, al).subs(at0)
        out[name] = dict(al=sp.simplify(d_al.subs(bd, 0)),
                         bsq=sp.simplify(sp.diff(d_al, bd, 2).subs(bd, 0) / 2),
                         u=sp.simplify(sp.diff(e, u).subs(at0).subs(bd, 0)),
                         sig=sp.simplify(sp.diff(e, sig).subs(at0).subs(bd, 0)),
                         ad=sp.simplify(sp.diff(e, ad).subs(at0).subs(bd, 0)))
    stuck_a = gam * sp.sin(al) - 2 * rho * u / zeta
    f = -(stuck_a * c - ad ** 2 * s) * zeta + 2 * u / rho
    out["stuck"] = dict(al=sp.diff(stuck_a, al).subs(at0), u=sp.diff(stuck_a, u),
                        f_al=sp.simplify(sp.diff(f, al).subs(at0)),
                        f_u=sp.simplify(sp.diff(f, u).subs(at0)))
    return out, (zeta, rho, nu, gam)


@pytest.mark.parametrize("model", ["paper", "no_beta_dot_sq"])
@pytest.mark.parametrize("sets", [[], ["zeta=6", "rho=0.3", "nu=0.08", "gamma=1.3"]])
def test_linearisation_is_the_first_order_series_of_the_model(model, sets):
    sym, (zeta, rho, nu, gam) = _symbolic_linearisation(model == "paper")
    p = params.load(CONFIG, [f"model={model}", *sets])
    lin = dwell_law.linearise(p)
    num = {zeta: p["zeta"], rho: p["rho"], nu: p["nu"], gam: p["gamma"]}
    ev = lambda e: float(sp.N(e.subs(num)))                                # noqa: E731
    want = {"lr": sym["alpha"]["al"], "lb": sym["alpha"]["bsq"], "au": sym["alpha"]["u"],
            "an": sym["alpha"]["sig"], "ba": sym["beta"]["al"], "bb": sym["beta"]["bsq"],
            "bu": sym["beta"]["u"], "bn": sym["beta"]["sig"], "ls": sym["stuck"]["al"],
            "su": sym["stuck"]["u"], "fa": sym["stuck"]["f_al"], "fu": sym["stuck"]["f_u"]}
    for k, e in want.items():
        assert getattr(lin, k) == pytest.approx(ev(e), rel=1e-6, abs=1e-9), k
    # alpha' does not enter at first order; rolling, beta'' = (f - nu sigma) / (2 rho)
    assert sym["alpha"]["ad"] == 0 and sym["beta"]["ad"] == 0
    assert sp.simplify(sym["beta"]["al"] - sym["stuck"]["f_al"] / (2 * rho)) == 0
    assert sp.simplify(sym["beta"]["u"] - sym["stuck"]["f_u"] / (2 * rho)) == 0


def test_observer_sensitivities_are_the_small_angle_ones():
    """Solving the first-order equations for alpha gives docs/observer.md's coefficients."""
    sym, (zeta, rho, nu, gam) = _symbolic_linearisation(False)
    al, u, sig, d, b2 = sp.symbols("alpha_h u_h sigma d b2")
    a, b = sym["alpha"], sym["beta"]
    sol = sp.solve([a["al"] * al + a["u"] * u + a["sig"] * sig - d,
                    b["al"] * al + b["u"] * u + b["sig"] * sig - b2], [al, u])[al]
    assert sp.simplify(sp.diff(sol, d) - (1 + rho ** 2) / gam) == 0
    assert sp.simplify(sp.diff(sol, b2) - rho * (1 + (zeta + 2) * rho ** 2 / zeta) / gam) == 0
    assert sp.simplify(sp.diff(sol, sig) - nu * rho ** 2 / (zeta * gam)) == 0
    for sets in ([], ["zeta=6", "rho=0.3", "nu=0.08", "gamma=1.3"]):
        p = params.load(CONFIG, sets)
        lin = dwell_law.linearise(p)
        for dd, bb, sg in ((1e-3, -2e-3, 1), (-4e-3, 1e-3, -1)):
            want, _u = small_angle(p["gamma"] + dd, bb, sg, p["zeta"], p["rho"], p["nu"],
                                   p["gamma"])
            assert lin.sa * dd + lin.sb * bb + lin.sn * sg == pytest.approx(want, rel=1e-6)


# --- the deterministic crossing (relative errors) ------------------------------------------

def _noise_free_crossing(p, widths):
    """The engine's plant and PID, noise-free: per width (t_in, t_stop, t_break, t_out,
    samples in the layer), times located to ~1e-6 (event log, fine stops in a period)."""
    plant, pid = Plant(p), DiscretePID.from_params(p)
    dt = p["dt"]
    ts, bds, snaps = [], [], {}
    while plant.t < 560.0:
        s = plant.sample()
        ts.append(s.t)
        bds.append(s.beta_dot)
        u = pid.update(s.alpha, s.alpha_dot)
        if s.beta_dot <= 0.0 and s.beta_dot > -2 * max(widths) and plant.t > 400:
            snaps[len(ts) - 1] = (copy.deepcopy(plant), u)
        plant.advance(u)
    ts, bds = np.array(ts), np.array(bds)
    ev = [(t, m) for t, m in plant.events if t > 400.0]
    t_stop = next(t for t, m in ev if m == 0)
    t_break = next(t for t, m in ev if m == -1 and t > t_stop)
    out = {}
    for w in widths:
        k = int(np.flatnonzero((bds[:-1] >= w) & (bds[1:] < w))[0])
        t_in = ts[k] + (bds[k] - w) / (bds[k] - bds[k + 1]) * dt      # linear on the branch
        j = int(np.flatnonzero((bds[:-1] > -w) & (bds[1:] <= -w))[0])
        pl, u = snaps[j]
        stops = list(ts[j] + dt * np.arange(1, 4000) / 4000)
        inner = pl.advance(u, stops)
        x = np.array([bds[j]] + [s.beta_dot for s in inner])
        tt = np.array([ts[j]] + stops)
        i = int(np.flatnonzero((x[:-1] > -w) & (x[1:] <= -w))[0])
        t_out = tt[i] + (x[i] + w) / (x[i] - x[i + 1]) * (tt[i + 1] - tt[i])
        samples = int(np.sum((ts > t_in) & (ts < t_out)))
        assert samples == int(np.sum(np.abs(bds[(ts > 400) & (ts < 560)]) < w))
        out[w] = (t_in, t_stop, t_break, t_out, samples)
    return out


def test_deterministic_crossing_closed_form_against_the_engine():
    p = params.load(CONFIG, ["observer.method=exact"])
    widths = [0.005, 0.05]
    got = _noise_free_crossing(p, widths)
    bdd = branch_beta_ddot(p, 1)
    assert dwell_law.stop_beta_ddot(p) == bdd == pytest.approx(-p["nu"] * p["rho"] / (
        (p["zeta"] + 2) * p["rho"] ** 2 + p["zeta"]))
    for w, (t_in, t_stop, t_break, t_out, samples) in got.items():
        phase = t_stop - math.floor(t_stop / p["dt"] + 1e-12) * p["dt"]
        c = dwell_law.crossing(p, w, phase=phase)
        assert c.decel == pytest.approx(w / abs(bdd), rel=1e-12)
        assert t_stop - t_in == pytest.approx(c.decel, rel=1e-3)
        assert t_break - t_stop == pytest.approx(c.stick, rel=1e-3)
        assert t_out - t_in == pytest.approx(c.total, rel=1e-3)
        assert c.samples == samples                       # the visit the Monte Carlo counts
        # averaged over the stop's phase: the expected count is total / dt
        avg = dwell_law.crossing(p, w)
        assert avg.samples == pytest.approx(avg.total / p["dt"], abs=0.6)


# --- the random walk: mean, first passage, the geometric limit ------------------------------

def _walk_visits(rng, w, mu, sd, n_walks, rho1=0.0):
    """Direct simulation: walks from far above through (-w, w); (samples inside, entries,
    visit lengths). rho1: lag-1 correlation of AR(1) increments (same N(mu, sd^2) marginal)."""
    k = 12 * sd + 4 * w + 20 * abs(mu)
    x = np.full(n_walks, w + k)
    z = rng.standard_normal(n_walks)
    inside_prev = np.zeros(n_walks, bool)
    run = np.zeros(n_walks, np.int64)
    samples = entries = 0
    lengths = []
    while np.any(x > -w - 8 * sd) or inside_prev.any():
        z = rho1 * z + math.sqrt(1 - rho1 ** 2) * rng.standard_normal(n_walks)
        x = x + mu + sd * z
        inside = np.abs(x) < w
        samples += int(inside.sum())
        entries += int((inside & ~inside_prev).sum())
        ended = inside_prev & ~inside
        lengths.extend(run[ended].tolist())
        run = np.where(inside, run + 1, 0)
        inside_prev = inside
    return samples, entries, np.array(lengths)


@pytest.mark.parametrize("w, mu, sd, rho1", [
    (0.05, -0.01, 0.02, 0.0),
    (0.02, -0.002, 0.01, 0.0),
    (0.05, -0.01, 0.02, 0.6),          # correlated increments: the mean is unchanged
    (0.01, -0.005, 0.1, 0.0),          # kicks >> w: about one sample
])
def test_walk_mean_is_the_direct_random_walk(w, mu, sd, rho1):
    rng = np.random.default_rng(3)
    samples, entries, _ = _walk_visits(rng, w, mu, sd, 4000, rho1)
    got = dwell_law.kac_mean(samples, entries)
    assert got == pytest.approx(dwell_law.walk_mean(w, mu, sd), rel=0.03)


def test_walk_mean_limits():
    w, mu = 0.05, -1e-3
    assert dwell_law.walk_mean(w, mu, 0.0) == 2 * w / abs(mu)    # deterministic: 2 w/|mu|
    assert dwell_law.walk_mean(w, mu, 1e-9) == pytest.approx(2 * w / abs(mu), rel=1e-3)
    assert dwell_law.walk_mean(w, mu, 1e3) == pytest.approx(1.0, abs=1e-3)     # kicks >> w
    assert dwell_law.walk_mean(w, 0.0, 0.01) == pytest.approx(
        2 * w / dwell_law.expected_min_abs(2 * w, 0.0, 0.01))


def test_walk_pmf_is_the_direct_first_passage():
    w, mu, sd = 0.02, -0.002, 0.015
    rng = np.random.default_rng(7)
    _s, _e, lengths = _walk_visits(rng, w, mu, sd, 4000)
    n, pmf = dwell.length_pmf(lengths, 5)
    want = dwell_law.walk_pmf(w, mu, sd, 5)
    np.testing.assert_allclose(pmf, want, atol=0.012)
    # the pmf's mean over all n is walk_mean (the entry density is the flux's)
    full = dwell_law.walk_pmf(w, mu, sd, 400)
    assert np.sum(np.arange(1, 401) * full) == pytest.approx(dwell_law.walk_mean(w, mu, sd),
                                                             rel=1e-3)
    assert float(np.trapezoid(dwell_law.entry_density(np.linspace(-w, w, 2001), w, mu, sd),
                              np.linspace(-w, w, 2001))) == pytest.approx(1.0, rel=1e-4)


def test_geometric_limits():
    # The paper's mechanism: the measured rate beta' + e, e ~ U(-b, b), beta' ~ 0: each
    # sample in the layer with chance q = w/b independently: geometric(1 - q); w = b/2 gives
    # the paper's geometric(1/2) and its 2 dt.
    b, w = 0.02, 0.01
    assert dwell_law.geometric_q_measured(w, b) == 0.5
    rng = np.random.default_rng(11)
    lengths = dwell.visit_lengths(np.abs(rng.uniform(-b, b, 400000)) < w)
    st = dwell.summarize(lengths, 0.1)
    assert st.mean_samples == pytest.approx(2.0, abs=0.03)
    n, pmf = dwell.length_pmf(lengths, 5)
    np.testing.assert_allclose(pmf, dwell.geometric_pmf(n, 0.5), atol=0.006)
    # Kicks much wider than the layer: the walk's visits are geometric(1 - q), q = 2 w f(0)
    w, sd = 0.005, 0.2
    q = dwell_law.geometric_q_walk(w, 0.0, sd)
    assert q == pytest.approx(2 * w / (sd * math.sqrt(2 * math.pi)), rel=1e-3)
    np.testing.assert_allclose(dwell_law.walk_pmf(w, 0.0, sd, 5),
                               dwell.geometric_pmf(np.arange(1, 6), 1 - q), atol=2e-4)
    # ... and not geometric(1/2) for kicks much narrower than the layer: entered with the
    # flux (undershoot) density, the first exit chance is int Phi(-t)^2 / int Phi(-t) dt =
    # 1 - 1/sqrt(2) for Gaussian kicks, and the tail is heavy (Sparre Andersen)
    from scipy.integrate import quad
    from scipy.stats import norm
    c = quad(lambda t: norm.cdf(-t) ** 2, 0, 40)[0] / quad(lambda t: norm.cdf(-t), 0, 40)[0]
    assert c == pytest.approx(1 - 1 / math.sqrt(2), rel=1e-6)
    small = dwell_law.walk_pmf(0.05, 0.0, 0.001, 5)
    assert small[0] == pytest.approx(c, abs=0.01)
    assert np.max(np.abs(small - dwell.geometric_pmf(np.arange(1, 6), 0.5))) > 0.15
    # The paper's geometric(1/2) and 2 samples come out of the walk at one width only: where
    # E[min(|D|, 2 w)] = w, w = 0.7352 sd (zero drift); there P(n) is geometric(1/2) to 3e-3.
    w_half = 0.7352 * 0.03
    assert dwell_law.walk_mean(w_half, 0.0, 0.03) == pytest.approx(2.0, rel=1e-4)
    np.testing.assert_allclose(dwell_law.walk_pmf(w_half, 0.0, 0.03, 5),
                               dwell.geometric_pmf(np.arange(1, 6), 0.5), atol=3e-3)
    assert dwell_law.walk_mean(0.5 * w_half, 0.0, 0.03) < 1.6
    assert dwell_law.walk_mean(2 * w_half, 0.0, 0.03) > 2.8


# --- the kicks and the reduced model --------------------------------------------------------

def test_kick_distribution_is_the_linear_loops():
    """Lyapunov sd and autocorrelation of the per-period beta' increment against the reduced
    model's own loop, rolling far from the layer (no_beta_dot_sq: coefficients as at rest)."""
    p = params.load(CONFIG, ["model=no_beta_dot_sq", "sensors.model=paper_additive",
                             "sensors.error_bound=0.01", "observer.method=inversion",
                             f"initial.A={a_plus(params.load(CONFIG)):.12g}", "initial.alpha=0.0",
                             "initial.beta_dot=3.0"])
    kk = dwell_law.kicks(p)
    cf = dwell_law.coefficient_vector(p)
    np.random.seed(5)
    y = np.array([0.0, 0.0, 3.0])
    mode, u_held, analyze, prev = 1, 0.0, p["initial.A"], None
    obs, ev, bd = np.empty(3), np.zeros(2, np.int64), []
    for _ in range(20000):
        add, bdd = dwell_law.sample_accel(y, mode, u_held, cf)
        dwell_law.observe(y, add, bdd, 2, p["sensors.error_bound"], False, cf, p["rho"], obs)
        if prev is not None:
            analyze += 0.5 * p["dt"] * (prev + obs[0])
        prev = obs[0]
        u = p["k1"] * obs[0] + p["k2"] * obs[1] + p["k3"] * analyze
        bd.append(y[2])
        mode = dwell_law.advance_linear(y, mode, u, p["dt"], cf, 8, ev)
        u_held = u
    d = np.diff(np.array(bd)[200:])
    assert mode == 1 and ev.sum() == 0
    assert d.std() == pytest.approx(kk.sd, rel=0.03)
    assert np.corrcoef(d[:-1], d[1:])[0, 1] == pytest.approx(kk.acf[0], abs=0.04)
    assert d.mean() == pytest.approx(kk.mu, abs=3 * kk.sd_long / math.sqrt(d.size) + 1e-6)
    assert kk.force_sd == pytest.approx(2 * p["rho"] * kk.sd / p["dt"])


def test_reduced_model_relative_errors_are_the_cores_channels():
    """The law's paper_relative (the caption) scales a2, the gyro and the rate and leaves
    b2 = x''/r exact: with a2 - gamma = 0 its estimate is the noise-free one (no_beta_dot_sq:
    the measured rate enters only through its sign). Its paper_relative_all scales b2 too;
    the two draw the same gyro and rate errors."""
    from numba import njit
    observe = dwell_law.observe

    @njit
    def seeded(seed, y, add, bdd, kind, bound, cf, rho, out):
        np.random.seed(seed)
        observe(y, add, bdd, kind, bound, False, cf, rho, out)

    p = params.load(CONFIG, ["observer.method=inversion", "model=no_beta_dot_sq"])
    cf = dwell_law.coefficient_vector(p)
    kinds = [SENSOR_CODES[m] for m in ("ideal", "paper_relative", "paper_relative_all")]
    y = np.array([0.0, 0.01, 0.3])
    for seed in range(20):
        ideal, cap, every = (np.empty(3) for _ in kinds)
        for kind, out in zip(kinds, (ideal, cap, every)):
            seeded(seed, y, 0.0, 0.02, kind, 0.05, cf, p["rho"], out)
        assert cap[0] == ideal[0] != every[0]
        assert cap[1] == every[1] != ideal[1] and cap[2] == every[2] != ideal[2]


def test_reduced_model_noise_free_is_the_engines_crossing():
    from wip_tools import mc_engine
    widths = [0.005, 0.01, 0.02, 0.05, 0.1]
    for dt in (0.1, 0.2):
        p = params.load(CONFIG, ["observer.method=exact", "sensors.model=ideal", f"dt={dt}"])
        r = mc_engine.simulate_batch(p, int(round(700 / dt)), [1], widths)
        pr = [x for x in dwell_law.predict(p, widths, 700.0, trajectories=2) if x.source == "true"]
        for k, x in enumerate(pr):
            assert r.counts_true[0, k] == 1
            assert abs(x.mean_samples - r.sums_true[0, k]) <= 1           # same visit, +-1 sample
            c = dwell_law.crossing(p, x.width)
            assert abs(c.samples - x.mean_samples) <= 1.0      # closed form, phase-averaged


def test_reduced_model_predicts_the_engine_with_additive_errors():
    from wip_tools import mc_engine
    p = params.load(CONFIG, NEAR + ["observer.method=inversion", "sensors.model=paper_additive",
                                    "sensors.error_bound=0.003"])
    widths = [0.01, 0.05]
    r = mc_engine.simulate_batch(p, 1500, np.arange(100, 148), widths)
    pr = {(x.width, x.source): x for x in dwell_law.predict(p, widths, 150.0, trajectories=400)}
    for k, w in enumerate(widths):
        for source, loop, N in (("true", r.sums_true, r.counts_true),
                                ("observed", r.sums_obs, r.counts_obs)):
            ms = dwell.summarize_clusters(loop[:, k], N[:, k], p["dt"])
            assert pr[(w, source)].agrees(ms), (w, source, pr[(w, source)].verdict(ms))
    # the paper's 2 dt is far from both
    assert pr[(0.05, "true")].mean_samples > 4


@pytest.mark.parametrize("sets, name", [
    (["observer.method=ukf"], "observer.method"),
    (["sensors.accel_definition=body"], "sensors.accel_definition"),
    (["model=hard_horizontal"], "model"),
    (["sensors.model=datasheet"], "sensors.model"),
])
def test_what_the_law_does_not_cover_is_refused(sets, name):
    with pytest.raises(params.ParameterError) as e:
        dwell_law.predict(params.load(CONFIG, sets), [0.01], 10.0)
    assert e.value.name == name


# --- the tools ------------------------------------------------------------------------------

def test_montecarlo_csv_has_the_law_beside_every_row(tmp_path):
    from wip_tools import montecarlo
    from wip_tools import montecarlo_cli
    out = tmp_path / "mc"
    rc = montecarlo_cli.main(["--config", CONFIG, "--set", "initial.beta_dot=0.05", "--noise",
                              "relative,additive", "--levels", "0.003", "--dt", "0.1", "--widths",
                              "0.01,0.05", "--trajectories", "8", "--duration", "120",
                              "--law-trajectories", "100", "--out-dir", str(out)])
    assert rc == 0
    rows = list(csv.DictReader(open(out / "montecarlo.csv")))
    assert len(rows) == 8
    for r in rows:
        assert float(r["predicted_mean_time"]) > 0
        assert float(r["predicted_ci_low"]) <= float(r["predicted_mean_time"]) \
            <= float(r["predicted_ci_high"])
        pm = [float(r[f"predicted_P{n}"]) for n in range(1, 6)]
        assert all(0 <= v <= 1 for v in pm) and sum(pm) <= 1 + 1e-9
        assert r["law_agrees"] in ("yes", "no", "untestable")
        assert r["law_verdict"].startswith({"yes": "law AGREES", "no": "law DISAGREES",
                                            "untestable": "law untestable"}[r["law_agrees"]])
        assert r["law_regime"]
    rel = [r for r in rows if r["noise"] == "paper_relative" and r["source"] == "true"]
    assert all(r["law_regime"] == "deterministic crossing" for r in rel)
    assert (out / "dwell_law.png").stat().st_size > 1000
    # --no-law: the columns stay, empty of a prediction
    rc = montecarlo_cli.main(["--config", CONFIG, "--set", "initial.beta_dot=0.05", "--noise",
                              "additive", "--levels", "0.003", "--widths", "0.01",
                              "--trajectories", "3", "--duration", "60", "--no-law", "--no-plots",
                              "--out-dir", str(out)])
    rows = list(csv.DictReader(open(out / "montecarlo.csv")))
    assert rc == 0 and all(r["predicted_mean_time"] == "nan" for r in rows)
    assert set(rows[0]) == set(montecarlo.CSV_COLUMNS)


def test_analyze_prints_the_law_beside_a_run(tmp_path, capsys):
    from wip_core.harness import loop
    from wip_tools import analyze
    sets = NEAR + ["observer.method=inversion", "sensors.model=paper_additive",
                   "sensors.error_bound=0.003"]
    res = loop.closed_loop(params.load(CONFIG, sets), 150.0)
    path = tmp_path / "run.csv"
    loop.write_csv(str(path), res.rows)
    js = tmp_path / "run.json"
    args = [str(path), "--config", CONFIG, "--widths", "0.01,0.05", "--no-plots",
            "--law-trajectories", "100", "--json", str(js)]
    for s in sets:
        args += ["--set", s]
    assert analyze.main(args) == 0
    out = capsys.readouterr().out
    assert "dwell-time law" in out and ("law AGREES" in out or "law DISAGREES" in out)
    rows = json.load(open(js))["rows"]
    assert all(r["law"]["mean_time"] > 0 and r["law"]["agrees"] in ("yes", "no", "untestable")
               for r in rows)
    assert analyze.main(args + ["--no-law"]) == 0
    assert "dwell-time law" not in capsys.readouterr().out
