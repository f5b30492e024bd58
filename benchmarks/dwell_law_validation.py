"""Validate the dwell-time law (wip_core.analysis.dwell_law) against the Monte Carlo engine.

Two phases, so that the long Monte Carlo runs once:

  python benchmarks/dwell_law_validation.py mc  [--grid|--offgrid] [--out out/dwell_law]
      runs the engine (wip_tools.montecarlo.run_grid, the settings of docs/analysis.md) and
      stores every setting's per-trajectory results in <out>/mc_<name>.npz;
  python benchmarks/dwell_law_validation.py law [--grid|--offgrid] [--out out/dwell_law]
      computes the law's prediction for every stored setting (true and observed beta'),
      prints the comparison (pass = prediction inside the measured 95 % CI or within 10 %
      of the measured mean), the list of failures, and writes <out>/law_<name>.csv and
      the predicted-vs-measured plot <out>/law_<name>.png.

The grid is docs/analysis.md's: noise {paper_relative, paper_additive} x b {0.003, 0.02,
0.05} x dt {0.1, 0.05, 0.2} x w {0.005, 0.01, 0.02, 0.05, 0.1}, 150 trajectories of T = 700
from the paper's initial state, base seed 0. The off-grid settings vary b, dt, w and nu
beyond it (listed in OFFGRID; the duration is scaled so that the noise-free wheel stops at
about 3/4 of it).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, "config", "wip.yaml")

GRID = dict(noises=("paper_relative", "paper_additive"), levels=(0.003, 0.02, 0.05),
            dts=(0.1, 0.05, 0.2), widths=(0.005, 0.01, 0.02, 0.05, 0.1), trajectories=150,
            duration=700.0)

# Off-grid: (name, sets, noise, b, dt, widths). Widths between and beyond the grid's.
OFFGRID = [
    ("additive b=0.01", [], "paper_additive", 0.01, 0.1, (0.0075, 0.03, 0.07)),
    ("additive b=0.006", [], "paper_additive", 0.006, 0.1, (0.0075, 0.03, 0.07)),
    ("additive b=0.001", [], "paper_additive", 0.001, 0.1, (0.0075, 0.03, 0.07)),
    ("additive b=0.003 dt=0.075", [], "paper_additive", 0.003, 0.075, (0.0075, 0.03, 0.07)),
    ("additive b=0.003 dt=0.15", [], "paper_additive", 0.003, 0.15, (0.0075, 0.03, 0.07)),
    ("additive b=0.01 dt=0.15", [], "paper_additive", 0.01, 0.15, (0.0075, 0.03, 0.07)),
    ("additive b=0.003 nu=0.03", ["nu=0.03"], "paper_additive", 0.003, 0.1, (0.0075, 0.03, 0.07)),
    ("additive b=0.003 nu=0.1", ["nu=0.1"], "paper_additive", 0.003, 0.1, (0.0075, 0.03, 0.07)),
    ("additive b=0.01 nu=0.1", ["nu=0.1"], "paper_additive", 0.01, 0.1, (0.0075, 0.03, 0.07)),
    ("relative b=0.02 dt=0.15", [], "paper_relative", 0.02, 0.15, (0.0075, 0.03, 0.07)),
    ("relative b=0.01 nu=0.03", ["nu=0.03"], "paper_relative", 0.01, 0.1, (0.0075, 0.03, 0.07)),
    ("relative b=0.01 nu=0.1", ["nu=0.1"], "paper_relative", 0.01, 0.1, (0.0075, 0.03, 0.07)),
]
OFF_TRAJ = 120


def base_params(sets=()):
    """Load the parameter file with the inversion observer.

    A changed nu starts on its own branch (initial.A = A+ of that nu, as the paper's initial
    state is for nu = 0.05).
    """
    from wip_core import params
    from wip_core.dynamics.model import a_plus
    p = params.load(CONFIG, ["observer.method=inversion", *sets])
    if any(s.startswith("nu=") for s in sets):
        p = params.validate({**p, "initial.A": a_plus(p)})
    return p


def offgrid_duration(p) -> float:
    """Long enough that the noise-free wheel has stopped at about 3/4 of it."""
    from wip_core.dynamics.model import branch_beta_ddot
    t_stop = abs(p["initial.beta_dot"] / branch_beta_ddot(p, 1))
    return float(math.ceil(t_stop / 0.75 / 10.0) * 10.0)


def settings(which: str):
    """(key, params, noise, b, dt, widths, trajectories, duration) per simulated setting."""
    out = []
    if which == "grid":
        p = base_params()
        for noise in GRID["noises"]:
            for b in GRID["levels"]:
                for dt in GRID["dts"]:
                    out.append((f"{noise} {b:g} {dt:g}", p, noise, b, dt, GRID["widths"],
                                GRID["trajectories"], GRID["duration"]))
    else:
        for name, sets, noise, b, dt, widths in OFFGRID:
            p = base_params(sets)
            out.append((name, p, noise, b, dt, widths, OFF_TRAJ, offgrid_duration(p)))
    return out


def _store(store, i, r):
    for name in ("sums_true", "counts_true", "hist_true", "sums_obs", "counts_obs",
                 "hist_obs", "info"):
        store[f"{i}:{name}"] = getattr(r, name)


def phase_mc(which: str, out_dir: str) -> None:
    from wip_tools import montecarlo
    os.makedirs(out_dir, exist_ok=True)
    t0 = time.perf_counter()
    store, meta = {}, []
    todo = settings(which)
    if which == "grid":
        # One run_grid call, as docs/analysis.md's command: the same cells, hence the same seeds.
        p = todo[0][1]
        cells, res, sec, periods = montecarlo.run_grid(
            p, list(GRID["noises"]), list(GRID["levels"]), list(GRID["dts"]),
            list(GRID["widths"]), GRID["trajectories"], GRID["duration"])
        for i, (c, s) in enumerate(zip(cells, todo)):
            assert (c.noise, c.level, c.dt) == (s[2], s[3], s[4])
            _store(store, i, res[c.index])
        print(f"grid: {periods} trajectory-periods in {sec:.1f} s ({periods / sec:.3g} /s)")
    else:
        for i, (key, p, noise, b, dt, widths, n_traj, duration) in enumerate(todo):
            t1 = time.perf_counter()
            cells, res, sec, periods = montecarlo.run_grid(
                p, [noise], [b], [dt], list(widths), n_traj, duration, base_seed=100 + i,
                stream=open(os.devnull, "w"))
            _store(store, i, res[cells[0].index])
            print(f"{key}: {periods} trajectory-periods in {time.perf_counter() - t1:.1f} s",
                  flush=True)
    for i, (key, p, noise, b, dt, widths, n_traj, duration) in enumerate(todo):
        meta.append({"key": key, "noise": noise, "b": b, "dt": dt, "widths": list(widths),
                     "trajectories": n_traj, "duration": duration, "nu": p["nu"],
                     "initial_A": p["initial.A"],
                     "base_seed": 0 if which == "grid" else 100 + i})
    np.savez_compressed(os.path.join(out_dir, f"mc_{which}.npz"), **store)
    with open(os.path.join(out_dir, f"mc_{which}.json"), "w") as fh:
        json.dump(meta, fh, indent=1)
    print(f"mc {which}: {len(meta)} settings in {time.perf_counter() - t0:.1f} s")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("phase", choices=("mc", "law"))
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--grid", dest="which", action="store_const", const="grid")
    g.add_argument("--offgrid", dest="which", action="store_const", const="offgrid")
    ap.set_defaults(which="grid")
    ap.add_argument("--out", default=os.path.join(ROOT, "out", "dwell_law"))
    ap.add_argument("--law-trajectories", type=int, default=600)
    args = ap.parse_args(argv)
    if args.phase == "mc":
        phase_mc(args.which, args.out)
    else:
        phase_law(args.which, args.out, args.law_trajectories)
    return 0


def load_mc(which: str, out_dir: str):
    meta = json.load(open(os.path.join(out_dir, f"mc_{which}.json")))
    z = np.load(os.path.join(out_dir, f"mc_{which}.npz"))
    return meta, z


def compare(which: str, out_dir: str, n_law: int):
    """Rows: one per setting x width x source, measured beside predicted."""
    from wip_core.analysis import dwell
    from wip_core.analysis import dwell_law
    from wip_core import params
    meta, z = load_mc(which, out_dir)
    rows = []
    t0 = time.perf_counter()
    for i, m in enumerate(meta):
        p = params.validate({**base_params(), "nu": m["nu"], "initial.A": m["initial_A"],
                             "dt": m["dt"], "h": min(0.01, m["dt"]), "sensors.model": m["noise"],
                             "sensors.error_bound": m["b"]})
        preds = dwell_law.predict(p, m["widths"], m["duration"], trajectories=n_law)
        info = z[f"{i}:info"]
        for pr in preds:
            k = m["widths"].index(pr.width)
            tag = "true" if pr.source == "true" else "obs"
            ms = dwell.summarize_clusters(z[f"{i}:sums_{tag}"][:, k], z[f"{i}:counts_{tag}"][:, k],
                                          m["dt"])
            h = z[f"{i}:hist_{tag}"][:, k, 1:].sum(0).astype(float)
            pmf = h[:5] / h.sum() if h.sum() else np.full(5, np.nan)
            rows.append({"key": m["key"], "noise": m["noise"], "b": m["b"], "dt": m["dt"],
                         "nu": m["nu"], "width": pr.width, "source": pr.source,
                         "fallen": int(info[:, 1].sum()), "trajectories": int(info.shape[0]),
                         "visits": ms.n_visits, "measured": ms.mean_samples,
                         "ci_low": ms.ci_samples[0], "ci_high": ms.ci_samples[1],
                         "predicted": pr.mean_samples, "pred_low": pr.ci_samples[0],
                         "pred_high": pr.ci_samples[1], "closed_form": pr.closed_form_samples,
                         "regime": pr.regime, "agrees": pr.agrees(ms),
                         "closed_agrees": (None if not math.isfinite(pr.closed_form_samples)
                                           else dwell_law.Prediction(
                                               pr.width, pr.source, pr.dt, pr.closed_form_samples,
                                               (0, 0), (), 0, math.nan, "", 0, 0).agrees(ms)),
                         "pmf_measured": [float(v) for v in pmf],
                         "pmf_predicted": list(pr.pmf), "law_fallen": pr.fallen,
                         "verdict": pr.verdict(ms)})
    print(f"law: {len(meta)} settings predicted in {time.perf_counter() - t0:.1f} s "
          f"({n_law} reduced-model trajectories each)")
    return rows


def fmt(v, d=3):
    return "nan" if v is None or not math.isfinite(v) else f"{v:.{d}g}"


def report(rows, which: str, out_dir: str) -> None:
    import csv
    path = os.path.join(out_dir, f"law_{which}.csv")
    keys = [k for k in rows[0] if not k.startswith("pmf")] + [
        f"{w}_P{n}" for w in ("measured", "predicted") for n in range(1, 6)]
    with open(path, "w", newline="") as fh:
        wr = csv.DictWriter(fh, keys, lineterminator="\n")
        wr.writeheader()
        for r in rows:
            d = {k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()
                 if not k.startswith("pmf")}
            for w in ("measured", "predicted"):
                for n in range(5):
                    d[f"{w}_P{n + 1}"] = f"{r['pmf_' + w][n]:.4g}"
            wr.writerow(d)
    for source in ("true", "observed"):
        sel = [r for r in rows if r["source"] == source]
        test = [r for r in sel if r["agrees"] is not None]
        up = [r for r in test if r["fallen"] == 0]
        ok = sum(bool(r["agrees"]) for r in test)
        oku = sum(bool(r["agrees"]) for r in up)
        cf = [r for r in test if r["closed_agrees"] is not None]
        okc = sum(bool(r["closed_agrees"]) for r in cf)
        print(f"\n{which}, {source} beta': law agrees in {ok}/{len(test)} settings "
              f"({100 * ok / max(len(test), 1):.0f} %); where no trajectory fell "
              f"{oku}/{len(up)} ({100 * oku / max(len(up), 1):.0f} %)"
              + (f"; closed form alone {okc}/{len(cf)} ({100 * okc / max(len(cf), 1):.0f} %)"
                 if cf else ""))
        print("| setting | w | fallen | measured [95% CI] (samples) | law [its CI] | "
              "closed form | regime | P(1..3) measured / law | ok |")
        print("|---|---|---|---|---|---|---|---|---|")
        for r in sel:
            pm = "/".join(fmt(v, 2) for v in r["pmf_measured"][:3])
            pp = "/".join(fmt(v, 2) for v in r["pmf_predicted"][:3])
            ok = {True: "yes", False: "**no**", None: "untestable"}[r["agrees"]]
            print(f"| {r['key']} | {r['width']:g} | {r['fallen']}/{r['trajectories']} | "
                  f"{fmt(r['measured'])} [{fmt(r['ci_low'])}, {fmt(r['ci_high'])}] | "
                  f"{fmt(r['predicted'])} [{fmt(r['pred_low'])}, {fmt(r['pred_high'])}] | "
                  f"{fmt(r['closed_form'])} | {r['regime']} | {pm} / {pp} | {ok} |")
    compact(rows, which)
    by_regime(rows)
    print(f"\nwrote {path}")
    plot(rows, which, out_dir)


def compact(rows, which: str) -> None:
    """Print the docs' table: per setting and width, measured / law as multiples of 2 dt."""
    for source in ("true", "observed"):
        keys = list(dict.fromkeys(r["key"] for r in rows))
        print(f"\n{which}, {source} beta': mean dwell / (2 dt), measured [95 % CI] / law; "
              "**bold** = the law disagrees")
        for key in keys:
            sel = [r for r in rows if r["key"] == key and r["source"] == source]
            cells = []
            for r in sel:
                txt = (f"{fmt(r['measured'] / 2)} [{fmt(r['ci_low'] / 2)}, "
                       f"{fmt(r['ci_high'] / 2)}] / {fmt(r['predicted'] / 2)}")
                cells.append(f"**{txt}**" if r["agrees"] is False else txt)
            ws = ", ".join(f"{r['width']:g}" for r in sel)
            print(f"| {key} | {ws} | " + " | ".join(cells) + f" | {sel[0]['fallen']}/"
                  f"{sel[0]['trajectories']} |")


def by_regime(rows) -> None:
    """How the closed form alone does, per mechanism (true beta')."""
    print("\nclosed form alone (true beta'), per mechanism: agrees / testable, "
          "median and range of closed form / measured")
    for reg in sorted({r["regime"] for r in rows if r["source"] == "true"}):
        sel = [r for r in rows if r["source"] == "true" and r["regime"] == reg
               and r["closed_agrees"] is not None]
        if not sel:
            continue
        q = np.array([r["closed_form"] / r["measured"] for r in sel])
        ok = sum(bool(r["closed_agrees"]) for r in sel)
        law = sum(bool(r["agrees"]) for r in sel)
        print(f"  {reg}: closed form {ok}/{len(sel)}, law {law}/{len(sel)}; closed/measured "
              f"median {np.median(q):.3g}, range {q.min():.3g}..{q.max():.3g}")


def plot(rows, which: str, out_dir: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, source in zip(axes, ("true", "observed")):
        for noise, mk in (("paper_relative", "s"), ("paper_additive", "o")):
            for up, col in ((True, "tab:blue"), (False, "tab:orange")):
                sel = [r for r in rows if r["source"] == source and r["noise"] == noise
                       and (r["fallen"] == 0) == up and r["visits"] > 1]
                if not sel:
                    continue
                x = np.array([r["measured"] * r["dt"] for r in sel])
                y = np.array([r["predicted"] * r["dt"] for r in sel])
                lo = np.array([r["ci_low"] * r["dt"] for r in sel])
                hi = np.array([r["ci_high"] * r["dt"] for r in sel])
                ax.errorbar(x, y, xerr=np.vstack([x - lo, hi - x]).clip(0), fmt=mk, ms=4,
                            color=col, mfc="none" if noise == "paper_relative" else col,
                            label=f"{noise.split('_')[1]}, "
                                  f"{'no falls' if up else 'some trajectories fell'}")
        lim = [min(r["measured"] * r["dt"] for r in rows if r["visits"] > 1) / 1.5,
               max(r["measured"] * r["dt"] for r in rows if r["visits"] > 1) * 1.5]
        ax.plot(lim, lim, "k-", lw=0.8)
        ax.fill_between(lim, [v / 1.1 for v in lim], [v * 1.1 for v in lim], color="0.85",
                        label="+-10 %")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("measured mean dwell time (Monte Carlo, 95 % CI)")
        ax.set_ylabel("predicted mean dwell time (law)")
        ax.set_title(f"{which}: {source} beta'")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    out = os.path.join(out_dir, f"law_{which}.png")
    fig.savefig(out, dpi=110)
    plt.close(fig)
    print(f"wrote {out}")


def phase_law(which: str, out_dir: str, n_law: int) -> None:
    rows = compare(which, out_dir, n_law)
    report(rows, which, out_dir)


if __name__ == "__main__":
    sys.exit(main())
