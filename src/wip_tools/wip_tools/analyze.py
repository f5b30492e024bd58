"""wip-analyze: the paper's plots and the dwell statistics near the upright position, for one run.

Input: a wip-simulate CSV, or a rosbag2 bag (MCAP or sqlite3) of the node suite with
/wip/true_state and, if recorded, /wip/estimate (both named arrays in the model's units,
stamped in SI seconds; time is converted back with T = sqrt(l/g) from --config).

Output (to --out-dir; <stem>: the CSV's name without .csv, or the bag folder's name), each
figure as .png (viewing) and .svg (papers), drawn by wip_tools.plot as wip-plot draws them,
every file printed with a one-line caption:
* <stem>_paper       the paper's two panels side by side: alpha(t) and the (beta, beta')
                     loop, observed (dashed) against true (solid), stops and reversals marked;
* <stem>_alpha       alpha(t) alone;
* <stem>_phase       the (beta, beta') loop alone, the layer |beta'| < w (narrowest w) shaded;
* <stem>_error       observed minus true, alpha and beta' (when an estimate was recorded);
* <stem>_dwell       samples per visit to |beta'| < w (narrowest w), true and observed bars
                     against the paper's geometric(1/2), the log axis on the data's range;
* a table on stdout: per width w and per source (true beta', observed beta'), the visits,
  mean time per visit with a Student-t confidence interval (visits taken as independent),
  and whether it agrees with the paper's 2 dt (wip_core.analysis.dwell);
* beside it the dwell-time law's prediction for the run (analysis.dwell_law: the parameters
  of --config / --set, which should be the run's, with the run's dt and length): predicted
  mean time with the law's CI, P(n = 1..3), the mechanism, and whether the run's figure
  agrees (inside its CI or within 10 %). --no-law leaves it out.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

from wip_core import params


def load_csv(path: str) -> dict[str, np.ndarray]:
    from wip_tools.plot import load_series
    return load_series(path)


TRUE_STATE = "/wip/true_state"
ESTIMATE = "/wip/estimate"
COMMAND = "/wip/effort_controller/commands"


def load_bag(path: str, cfg: params.Config) -> dict[str, np.ndarray]:
    """Read the series of load_csv from a bag: /wip/true_state, /wip/estimate if recorded.

    Every named value of the true state is kept (u, contact, z, ...); without u in it the
    torque is the last /wip/effort_controller/commands logged before each true state. The
    estimate gives alpha_obs, beta_obs, beta_dot_obs and obs_valid on the truth's samples.
    """
    cfg = params.config(cfg)
    from rosbags.rosbag2 import Reader

    from .bagio import typestore

    ts = typestore()
    T = cfg.T
    series: dict[str, dict[str, list]] = {TRUE_STATE: {}, ESTIMATE: {}}
    stamps: dict[str, list] = {TRUE_STATE: [], ESTIMATE: []}
    logged: dict[str, list] = {TRUE_STATE: [], COMMAND: []}
    commands: list[float] = []
    with Reader(path) as r:
        conns = [c for c in r.connections if c.topic in series or c.topic == COMMAND]
        if not any(c.topic == TRUE_STATE for c in conns):
            raise ValueError(f"{path}: no /wip/true_state in the bag (record it: wip-record "
                             "records every /wip topic by default)")
        for c, t_log, data in r.messages(connections=conns):
            m = ts.deserialize_cdr(data, c.msgtype)
            if c.topic == COMMAND:
                if len(m.data):
                    logged[COMMAND].append(t_log)
                    commands.append(float(m.data[0]))
                continue
            if c.topic == TRUE_STATE:
                logged[TRUE_STATE].append(t_log)
            st = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
            stamps[c.topic].append(st / T)
            for name, v in zip(m.name, m.position):
                series[c.topic].setdefault(name, []).append(float(v))
    tr = {k: np.array(v) for k, v in series[TRUE_STATE].items()}
    for need in ("alpha", "beta", "beta_dot"):
        if need not in tr:
            raise ValueError(f"{path}: /wip/true_state has no '{need}'")
    out = {"t": np.array(stamps[TRUE_STATE]), **tr}
    if "u" not in out and commands:
        k = np.searchsorted(np.array(logged[COMMAND]), np.array(logged[TRUE_STATE]),
                            side="right") - 1
        out["u"] = np.where(k >= 0, np.array(commands)[np.maximum(k, 0)], 0.0)
    est = {k: np.array(v) for k, v in series[ESTIMATE].items()}
    if est:
        te = np.array(stamps[ESTIMATE])
        # Estimates are published per sample the observer used: align them on the truth's
        # time axis (NaN where the observer published nothing).
        idx = np.searchsorted(out["t"], te)
        near = np.abs(out["t"][np.minimum(idx, out["t"].size - 1)] - te) < 1e-6
        ok = (idx < out["t"].size) & near
        for src, dst in (("alpha", "alpha_obs"), ("beta_dot", "beta_dot_obs"),
                         ("beta", "beta_obs"), ("valid", "obs_valid")):
            if src in est:
                a = np.full(out["t"].size, np.nan)
                a[idx[ok]] = est[src][ok]
                out[dst] = a
    return out


def dwell_table(d: dict, dt: float, widths, conf: float) -> list[dict]:
    # numba: imported when a run is analysed, not for --help
    from wip_core.analysis import dwell
    rows = []
    for w in widths:
        for source, key in (("true", "beta_dot"), ("observed", "beta_dot_obs")):
            if key not in d:
                continue
            x = d[key]
            if not np.all(np.isfinite(x)):
                # Samples without an estimate end a visit (they cannot continue one).
                x = np.where(np.isfinite(x), x, np.inf)
            lengths = dwell.visit_lengths(np.abs(x) < w)
            st = dwell.summarize(lengths, dt, conf)
            rows.append({"width": w, "source": source, "visits": st.n_visits,
                         "mean_time": st.mean_time, "ci_low": st.ci_time[0],
                         "ci_high": st.ci_time[1], "paper_2dt": st.paper_time,
                         "agrees": st.agrees, "verdict": st.verdict(),
                         "lengths": lengths.tolist()})
    return rows


def too_short(d: dict, rows) -> str:
    """Why the run answers none of the dwell questions (one line), or ''."""
    if any(r["agrees"] is not None for r in rows):
        return ""
    most = max(rows, key=lambda r: r["visits"])
    return (f"t = {d['t'][0]:g}..{d['t'][-1]:g} is too short for the dwell statistics: at most "
            f"{most['visits']} complete visit(s) to |beta'| < {most['width']:g} ({most['source']})"
            ", 2 are needed (with the paper's initial state the wheel first stops near t = 523)"
            "; the dwell-time law is skipped")


LAW_BUDGET = 2_000_000     # trajectory-periods of the law's reduced model per wip-analyze call


def law_for_run(args, d: dict, dt: float, widths) -> tuple[dict, str]:
    """{(w, source): Prediction} for the run's protocol, and a note when there is none."""
    from wip_core.analysis import dwell_law    # scipy.stats: only when the law is asked for
    from wip_core.harness.cli import load_config
    try:
        cfg = load_config(args)
        cfg = params.config(params.validate({**cfg.flat(), "dt": dt, "h": min(cfg.h, dt)}))
        duration = float(d["t"][-1] - d["t"][0])
        # at most LAW_BUDGET trajectory-periods (about a second): long runs get fewer
        n_traj = max(20, min(args.law_trajectories, int(LAW_BUDGET * dt / max(duration, dt))))
        preds = dwell_law.predict(cfg, widths, duration, trajectories=n_traj)
    except (params.ParameterError, ValueError) as e:
        return {}, f"no prediction ({e})"
    note = (f"prediction for {cfg.sensors.model} b = {cfg.sensors.error_bound:g}, observer "
            f"{cfg.observer.method}, dt = {dt:g}, T = {duration:g} from --config/--set "
            f"({n_traj} reduced-model trajectories); it assumes the run used these parameters")
    return {(pr.width, pr.source): pr for pr in preds}, note


def plot(d: dict, rows, stem: str, out_dir: str, widths) -> list[tuple[str, str]]:
    """Write wip-plot's figures (wip_tools.plot) and the dwell histogram; (path, caption)s."""
    from wip_tools.plot import dwell_figure, figures, save

    figs = figures(d, layer=widths[0])
    figs.append(("dwell", *dwell_figure(rows, widths[0])))
    return save(figs, stem, out_dir)


def main(argv=None) -> int:
    from wip_core.harness.cli import EXIT_CODES, common_args

    ap = argparse.ArgumentParser(prog="wip-analyze", description=__doc__, epilog=EXIT_CODES,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("input", help="wip-simulate CSV, or a bag folder")
    common_args(ap)
    ap.add_argument("--widths", default="0.005,0.01,0.02,0.05",
                    help="layer widths w for |beta'| < w, comma-separated")
    ap.add_argument("--dt", type=float, default=None,
                    help="sample period (default: the median spacing of the samples)")
    ap.add_argument("--conf", type=float, default=0.95)
    ap.add_argument("--out-dir", default=None,
                    help="folder for the PNGs (default: beside the input)")
    ap.add_argument("--json", default=None, help="also write the table as JSON here")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--no-law", action="store_true",
                    help="leave out the dwell-time law's prediction")
    ap.add_argument("--law-trajectories", type=int, default=400,
                    help="trajectories of the law's reduced model (fewer for long runs: "
                         "at most 2e6 trajectory-periods)")
    args = ap.parse_args(argv)
    from wip_core.analysis import dwell      # numba: after --help
    try:
        widths = [float(w) for w in args.widths.split(",") if w.strip()]
        if not widths or not all(math.isfinite(w) and w > 0 for w in widths):
            raise ValueError(f"--widths {args.widths!r}: finite values > 0")
        if not 0 < args.conf < 1:
            raise ValueError("--conf must be in (0, 1)")
        if args.dt is not None and not (args.dt > 0 and math.isfinite(args.dt)):
            raise params.ParameterError("--dt", args.dt, "a finite sample period > 0")
        if args.law_trajectories < 2:
            raise params.ParameterError(
                "--law-trajectories", args.law_trajectories, "an integer >= 2")
        from wip_core.harness.cli import load_config, output_folder
        loaded = load_config(args)       # a bad --config / --set is refused for a CSV too
        for path, option, is_dir in ((args.out_dir, "--out-dir", True),
                                     (args.json, "--json", False)):
            if path:
                output_folder(path, "wip-analyze", option, is_dir)
        if os.path.isdir(args.input):
            d = load_bag(args.input, loaded)
        else:
            d = load_csv(args.input)
        if d["t"].size < 3:
            raise ValueError(f"{args.input}: {d['t'].size} samples; need at least 3")
        dt = args.dt or float(np.median(np.diff(d["t"])))
        if not dt > 0:
            raise ValueError(f"{args.input}: sample times do not increase")
        rows = dwell_table(d, dt, widths, args.conf)
    except (OSError, ValueError, KeyError, params.ParameterError) as e:
        print(f"wip-analyze: {e}", file=sys.stderr)
        return 2
    law, law_note = {}, ""
    short = too_short(d, rows)
    if not args.no_law and not short:
        law, law_note = law_for_run(args, d, dt, widths)
    print(f"wip-analyze: {args.input}: {d['t'].size} samples, dt = {dt:.6g}, "
          f"paper's mean dwell 2 dt = {2 * dt:.6g}")
    if short:
        print(f"wip-analyze: {short}")
    print("| w | beta' | visits | mean dwell | CI | 2 dt? |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        ag = {True: "yes", False: "no", None: "untestable"}[r["agrees"]]
        print(f"| {r['width']:g} | {r['source']} | {r['visits']} | {r['mean_time']:.4g} | "
              f"{r['ci_low']:.4g}..{r['ci_high']:.4g} | {ag} |")
    for r in rows if not short else ():
        print(f"  w={r['width']:g} {r['source']}: {r['verdict']}")
    if law_note:
        print(f"  law: {law_note}")
    if law:
        print("dwell-time law (wip_core.analysis.dwell_law) beside the run:")
        print("| w | beta' | measured mean dwell | law | law CI | law P(1..3) | mechanism | "
              "law agrees? |")
        print("|---|---|---|---|---|---|---|---|")
        for r in rows:
            pr = law.get((r["width"], r["source"]))
            if pr is None:
                continue
            st = dwell.summarize(r["lengths"], dt, args.conf)
            a = {True: "yes", False: "no", None: "untestable"}[pr.agrees(st)]
            r["law"] = {"mean_time": pr.mean_time, "ci_time": list(pr.ci_time),
                        "pmf": list(pr.pmf), "regime": pr.regime, "agrees": a,
                        "verdict": pr.verdict(st)}
            pmf = "/".join(f"{v:.2f}" for v in pr.pmf[:3])
            print(f"| {r['width']:g} | {r['source']} | {r['mean_time']:.4g} | "
                  f"{pr.mean_time:.4g} | {pr.ci_time[0]:.4g}..{pr.ci_time[1]:.4g} | {pmf} | "
                  f"{pr.regime} | {a} |")
        for r in rows:
            if "law" in r:
                print(f"  w={r['width']:g} {r['source']}: {r['law']['verdict']}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"dt": dt, "rows": [{k: v for k, v in r.items()} for r in rows]}, fh)
    if not args.no_plots:
        out_dir = args.out_dir or os.path.dirname(os.path.abspath(args.input.rstrip("/")))
        stem = os.path.splitext(os.path.basename(args.input.rstrip("/")))[0]
        for f, caption in plot(d, rows, stem, out_dir, widths):
            print(f"  wrote {f}: {caption}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
