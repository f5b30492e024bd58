"""wip-montecarlo: dwell time near the upright over a grid of noise model x level x dt x w.

For every setting (sensor noise model sensors.model, its bound sensors.error_bound, dt) it
runs --trajectories independent noisy closed-loop trajectories (wip_tools.mc_engine: the
core's sensors and observer compiled into one loop, parallel over trajectories) from the
parameter file's initial state, and for every layer width w measures the visits to
|beta'| < w of the true beta' and of the measured one. The mean time per visit, with a
cluster confidence interval over trajectories (wip_core.analysis.dwell.summarize_clusters), is set
against the paper's 2 dt, and each row of the CSV says in plain words whether it agrees.

Beside every measured row stands the dwell-time law's prediction (wip_core.analysis.dwell_law,
docs/analysis.md): predicted_mean_time with the law's own CI, predicted P(n = 1..5) next to
the measured ones, the closed form of the regime, the mechanism, and a one-line verdict
(law_agrees: the prediction inside the measured 95 % CI or within 10 % of the measured
mean). dwell_law.png plots predicted against measured over the whole grid. --no-law skips it.

Backends: 'local' (default; numba threads on this machine) or 'dask' (chunks of
trajectories as tasks on a dask.distributed cluster, --scheduler ADDRESS, or a local
cluster when no address is given); the results do not depend on the backend.
"""
from __future__ import annotations

import csv
import itertools
import math
import os
import socket
import sys
import time
from dataclasses import dataclass

import numpy as np

from wip_core.analysis import dwell
from wip_core.analysis import dwell_law
from wip_core import params
from wip_core.sensing.noise_codes import SENSOR_CODES

from .mc_engine import BatchResult, check_supported, simulate_batch

ALIASES = {"relative": "paper_relative", "relative_all": "paper_relative_all",
           "additive": "paper_additive"}
PMF_COLUMNS = tuple(f"{w}_P{n}" for w in ("measured", "predicted")
                    for n in range(1, dwell_law.PMF_N + 1))
CSV_COLUMNS = ("observer", "noise", "level", "dt", "width", "source", "trajectories", "periods",
               "fallen", "rejected", "visits", "mean_samples", "mean_time", "ci_low",
               "ci_high", "paper_2dt", "ratio_to_2dt", "agrees", "verdict",
               "predicted_mean_time", "predicted_ci_low", "predicted_ci_high",
               "closed_form_time", "law_regime", "law_agrees", "law_verdict") + PMF_COLUMNS


@dataclass(frozen=True)
class Cell:
    """One simulated setting; the widths are evaluated on the same trajectories."""

    index: int
    noise: str
    level: float
    dt: float


@dataclass(frozen=True)
class Chunk:
    cell: Cell
    pos: int          # order of this chunk within its cell
    params: dict
    n_periods: int
    seeds: tuple
    widths: tuple
    lmax: int


def run_chunk(ch: Chunk) -> tuple[int, int, BatchResult]:
    """Run one task: top-level and picklable, so any backend can ship it."""
    return ch.cell.index, ch.pos, simulate_batch(ch.params, ch.n_periods,
                                                 np.array(ch.seeds, dtype=np.int64), ch.widths,
                                                 ch.lmax)


def seeds_for(base_seed: int, cell: Cell, n: int) -> np.ndarray:
    """Independent, reproducible seeds per cell (numba's MT19937 takes 32-bit seeds)."""
    ss = np.random.SeedSequence(base_seed, spawn_key=(cell.index,))
    return ss.generate_state(n, dtype=np.uint32).astype(np.int64)


class Progress:
    """A plain progress bar on stderr (a line per 10 % when stderr is not a terminal)."""

    def __init__(self, total: int, label: str, stream=None):
        self.total, self.label = total, label
        self.stream = stream or sys.stderr
        self.done = 0
        self.t0 = time.perf_counter()
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self._last_decile = -1

    def update(self, k: int = 1, rate_unit: float = 0.0) -> None:
        self.done += k
        el = time.perf_counter() - self.t0
        frac = self.done / max(self.total, 1)
        eta = el / frac - el if frac > 0 else float("nan")
        bar = "#" * int(30 * frac) + "." * (30 - int(30 * frac))
        msg = (f"{self.label} [{bar}] {self.done}/{self.total} "
               f"{el:6.1f}s elapsed, ETA {eta:5.1f}s")
        if self.tty:
            self.stream.write("\r" + msg + ("\n" if self.done >= self.total else ""))
            self.stream.flush()
        elif int(10 * frac) != self._last_decile:
            self._last_decile = int(10 * frac)
            self.stream.write(msg + "\n")
            self.stream.flush()


def make_chunks(cfg: params.Config, cells, duration: float, n_traj: int, widths, chunk: int,
                base_seed: int, lmax: int) -> list[Chunk]:
    cfg = params.config(cfg)
    chunks = []
    for cell in cells:
        pc = cell_params(cfg, cell)
        check_supported(pc)
        n_periods = int(round(duration / cell.dt))
        seeds = seeds_for(base_seed, cell, n_traj)
        for k in range(0, n_traj, chunk):
            chunks.append(Chunk(cell, k // chunk, pc, n_periods,
                                tuple(int(s) for s in seeds[k:k + chunk]), tuple(widths), lmax))
    return chunks


def run_local(chunks, progress: Progress):
    for ch in chunks:
        yield run_chunk(ch)
        progress.update(1)


CONNECT_TIMEOUT_S = 10      # the dask scheduler must answer within this


def reachable(scheduler: str) -> None:
    """Raise OSError at once if nothing listens at a tcp:// scheduler's address.

    dask's Client retries a refused connection until its timeout; a wrong address is said
    without that wait.
    """
    from urllib.parse import urlsplit
    url = urlsplit(scheduler if "://" in scheduler else "tcp://" + scheduler)
    if url.scheme == "tcp" and url.hostname and url.port:
        socket.create_connection((url.hostname, url.port), timeout=CONNECT_TIMEOUT_S).close()


def run_dask(chunks, progress: Progress, scheduler: str | None):
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError as e:
        raise RuntimeError("the dask backend needs dask.distributed: "
                           "pip install 'dask[distributed]'") from e
    cluster = None
    if scheduler:
        try:
            reachable(scheduler)
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as e:
            raise RuntimeError(f"--scheduler {scheduler}: cannot reach the dask scheduler "
                               f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})"
                               ) from None
    else:
        # In-process, no dashboard: nothing listens on a network address.
        cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                               dashboard_address=None)
        client = Client(cluster)
    try:
        futures = client.map(run_chunk, chunks, pure=False)
        # This client's loop: as_completed would otherwise take the caller's current client's
        # (one opened with `with Client(...)`), and results then arrive seconds late.
        for fut in as_completed(futures, loop=client.loop):
            yield fut.result()
            progress.update(1)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def run_grid(cfg: params.Config, noises, levels, dts, widths, n_traj: int, duration: float,
             base_seed: int = 0, chunk: int = 64, lmax: int = 200, backend: str = "local",
             scheduler: str | None = None, stream=None):
    """Run every cell; returns (cells, {cell index: BatchResult}, seconds, periods)."""
    cfg = params.config(cfg)
    for n in noises:
        if n not in SENSOR_CODES:
            raise params.ParameterError("--noise", n, f"one of {sorted(SENSOR_CODES)}")
    if n_traj < 2:
        raise params.ParameterError("--trajectories", n_traj, "an integer >= 2 (for a CI)")
    if not (duration > 0 and math.isfinite(duration)):
        raise params.ParameterError("--duration", duration, "a finite value > 0")
    if chunk < 1:
        raise params.ParameterError("--chunk", chunk, "an integer >= 1")
    cells = [Cell(i, n, float(lv), float(dt)) for i, (n, lv, dt)
             in enumerate(itertools.product(noises, levels, dts))]
    chunks = make_chunks(cfg, cells, duration, n_traj, widths, chunk, base_seed, lmax)
    progress = Progress(len(chunks), "wip-montecarlo", stream)
    parts: dict[int, list] = {c.index: [] for c in cells}
    t0 = time.perf_counter()
    if backend == "local":
        it = run_local(chunks, progress)
    elif backend == "dask":
        it = run_dask(chunks, progress, scheduler)
    else:
        raise params.ParameterError("--backend", backend, "'local' or 'dask'")
    for idx, pos, res in it:
        parts[idx].append((pos, res))
    seconds = time.perf_counter() - t0
    results = {}
    for c in cells:
        # A distributed backend finishes chunks in any order: put trajectories back in order.
        ordered = sorted(parts[c.index], key=lambda x: x[0])
        results[c.index] = BatchResult.concat([r for _, r in ordered])
    periods = sum(int(r.info[:, 0].sum()) for r in results.values())
    return cells, results, seconds, periods


def cell_params(cfg: params.Config, cell: Cell) -> params.Config:
    """Return the validated parameters of one cell (what make_chunks simulates)."""
    cfg = params.config(cfg)
    return params.config(params.validate({
        **cfg.flat(), "dt": cell.dt, "h": min(cfg.h, cell.dt), "sensors.model": cell.noise,
        "sensors.error_bound": cell.level}))


def law_predictions(cfg: params.Config, cells, widths, duration: float, trajectories: int = 600,
                    seed: int = 16, lmax: int = 200, conf: float = 0.95) -> dict:
    """Return {(cell index, width, source): dwell_law.Prediction}.

    A cell the law does not cover maps to the ParameterError's text.
    """
    cfg = params.config(cfg)
    out = {}
    for c in cells:
        try:
            preds = dwell_law.predict(cell_params(cfg, c), widths, duration, trajectories, seed,
                                      lmax, conf)
        except params.ParameterError as e:
            for w in widths:
                for source in ("true", "observed"):
                    out[(c.index, float(w), source)] = str(e)
            continue
        for pr in preds:
            out[(c.index, pr.width, pr.source)] = pr
    return out


def _pmf(hist, k: int) -> list[float]:
    h = hist[:, k, 1:].sum(0).astype(float)
    tot = h.sum()
    n = dwell_law.PMF_N
    return [float(v) for v in (h[:n] / tot if tot else np.full(n, np.nan))]


def _law_columns(pr, st: dwell.DwellStats, measured_pmf) -> dict:
    d = {f"measured_P{n + 1}": measured_pmf[n] for n in range(dwell_law.PMF_N)}
    if pr is None or isinstance(pr, str):
        d.update({"predicted_mean_time": math.nan, "predicted_ci_low": math.nan,
                  "predicted_ci_high": math.nan, "closed_form_time": math.nan,
                  "law_regime": "", "law_agrees": "untestable",
                  "law_verdict": pr or "law not computed (--no-law)"})
        d.update({f"predicted_P{n + 1}": math.nan for n in range(dwell_law.PMF_N)})
        return d
    a = pr.agrees(st)
    d.update({"predicted_mean_time": pr.mean_time, "predicted_ci_low": pr.ci_time[0],
              "predicted_ci_high": pr.ci_time[1], "closed_form_time": pr.closed_form_time,
              "law_regime": pr.regime,
              "law_agrees": {True: "yes", False: "no", None: "untestable"}[a],
              "law_verdict": pr.verdict(st)})
    d.update({f"predicted_P{n + 1}": pr.pmf[n] for n in range(dwell_law.PMF_N)})
    return d


def table_rows(cells, results, widths, conf: float = 0.95, observer: str = "",
               law: dict | None = None) -> list[dict]:
    rows = []
    law = law or {}
    for c in cells:
        r = results[c.index]
        n_traj = r.info.shape[0]
        for k, w in enumerate(widths):
            for source, sums, cnts, hist in (("true", r.sums_true, r.counts_true, r.hist_true),
                                             ("observed", r.sums_obs, r.counts_obs, r.hist_obs)):
                st = dwell.summarize_clusters(sums[:, k], cnts[:, k], c.dt, conf)
                lo, hi = st.ci_time
                rows.append({
                    "observer": observer, "noise": c.noise, "level": c.level, "dt": c.dt,
                    "width": w,
                    "source": source, "trajectories": n_traj,
                    "periods": int(r.info[:, 0].max()),
                    "fallen": int(r.info[:, 1].sum()), "rejected": int(r.info[:, 2].sum()),
                    "visits": st.n_visits, "mean_samples": st.mean_samples,
                    "mean_time": st.mean_time, "ci_low": lo, "ci_high": hi,
                    "paper_2dt": st.paper_time,
                    "ratio_to_2dt": st.mean_samples / dwell.PAPER_MEAN_SAMPLES,
                    "agrees": {True: "yes", False: "no", None: "untestable"}[st.agrees],
                    "verdict": st.verdict(),
                    **_law_columns(law.get((c.index, float(w), source)), st, _pmf(hist, k))})
    return rows


def write_table(path: str, rows) -> None:
    with open(path, "w", encoding="utf-8", newline="") as fh:
        wr = csv.DictWriter(fh, CSV_COLUMNS, lineterminator="\n")
        wr.writeheader()
        for r in rows:
            wr.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})


def markdown_table(rows, source: str = "true") -> str:
    head = ("| noise | level | dt | w | visits | mean dwell | 95% CI | / 2dt | fallen | 2 dt? "
            "| law | law? |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        if r["source"] != source:
            continue
        lines.append(
            f"| {r['noise']} | {r['level']:g} | {r['dt']:g} | {r['width']:g} | {r['visits']} | "
            f"{r['mean_time']:.4g} | {r['ci_low']:.4g}..{r['ci_high']:.4g} | "
            f"{r['ratio_to_2dt']:.3g} | {r['fallen']}/{r['trajectories']} | {r['agrees']} | "
            f"{r['predicted_mean_time']:.4g} | {r['law_agrees']} |")
    return "\n".join(lines)


MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")
LINES = ("-", "--", ":", "-.")


def _style(j: int, lw: float = 1.0) -> dict:
    """Marker and line style of the j-th curve, so that coinciding curves stay readable."""
    return {"marker": MARKERS[j % len(MARKERS)], "ls": LINES[j % len(LINES)], "ms": 4,
            "lw": lw, "mfc": "none" if j % 2 else None}


def _nudge(j: int, n: int) -> float:

    return 1.0 + 0.05 * (j - (n - 1) / 2.0)


def plot(cells, results, rows, widths, out_dir: str, lmax: int) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    dts = sorted({c.dt for c in cells})
    for source in ("true", "observed"):
        fig, axes = plt.subplots(1, len(dts), figsize=(5.5 * len(dts), 4.2), squeeze=False)
        keys = sorted({(r["noise"], r["level"]) for r in rows})
        for ax, dt in zip(axes[0], dts):
            for j, key in enumerate(keys):
                sel = [r for r in rows if r["source"] == source and r["dt"] == dt
                       and (r["noise"], r["level"]) == key and r["visits"] > 0]
                if not sel:
                    continue
                x = np.array([r["width"] for r in sel])
                y = np.array([r["mean_time"] for r in sel]) / (2 * dt)
                lo = np.array([r["ci_low"] for r in sel]) / (2 * dt)
                hi = np.array([r["ci_high"] for r in sel]) / (2 * dt)
                yerr = np.vstack([np.maximum(y - lo, 0), np.maximum(hi - y, 0)])
                yerr = np.where(np.isfinite(yerr), yerr, 0.0)
                # Settings whose ratios coincide (the relative errors': the ratio hardly
                # depends on b) stay apart: each its own marker and line, nudged along x.
                ax.errorbar(x * _nudge(j, len(keys)), y, yerr=yerr, capsize=2,
                            **_style(j), label=f"{key[0]} {key[1]:g}")
            ax.axhline(1.0, color="k", lw=0.8, ls="--", label="paper: 2 dt")
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("layer width w  (|beta'| < w)")
            ax.set_ylabel("mean dwell time / (2 dt)")
            ax.set_title(f"{source} beta', dt = {dt:g}")
            ax.grid(alpha=0.3, which="both")
        axes[0][-1].legend(fontsize=7, loc="best")
        fig.tight_layout()
        out = os.path.join(out_dir, f"dwell_ratio_{source}.png")
        fig.savefig(out, dpi=110)
        plt.close(fig)
        written.append(out)

    # Visit-length distributions at the narrowest width, against geometric(1/2).
    k = 0
    fig, axes = plt.subplots(1, len(dts), figsize=(5.5 * len(dts), 4.2), squeeze=False)
    for ax, dt in zip(axes[0], dts):
        for j, c in enumerate(cells):
            if c.dt != dt:
                continue
            h = results[c.index].hist_true[:, k, 1:].sum(0).astype(float)
            if h.sum() == 0:
                continue
            n = np.arange(1, lmax + 1)
            ax.step(n, h / h.sum(), where="mid", markevery=(j % 3, 3),
                    **_style(j, lw=1.2), label=f"{c.noise} {c.level:g}")
        n = np.arange(1, 31)
        ax.plot(n, dwell.geometric_pmf(n, 0.5), "k--", label="geometric(1/2) (paper)")
        ax.set_yscale("log")
        ax.set_xscale("log")
        ax.set_xlabel("samples per visit n")
        ax.set_ylabel("P(n)")
        ax.set_title(f"true beta', w = {widths[k]:g}, dt = {dt:g} (n >= {lmax} pooled)")
        ax.grid(alpha=0.3, which="both")
    axes[0][-1].legend(fontsize=7, loc="best")
    fig.tight_layout()
    out = os.path.join(out_dir, "dwell_pmf.png")
    fig.savefig(out, dpi=110)
    plt.close(fig)
    written.append(out)
    if any(math.isfinite(r["predicted_mean_time"]) for r in rows):
        written.append(plot_law(rows, out_dir))
    return written


def plot_law(rows, out_dir: str) -> str:
    """Plot predicted (the law, with its CI) against measured (95 % CI) mean dwell time.

    Every row of the grid, both sources; the +-10 % band of the agreement test shaded.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 5), squeeze=False)
    for ax, source in zip(axes[0], ("true", "observed")):
        sel = [r for r in rows if r["source"] == source and r["visits"] > 1
               and math.isfinite(r["predicted_mean_time"]) and r["mean_time"] > 0]
        if not sel:
            ax.set_visible(False)
            continue
        for noise in sorted({r["noise"] for r in sel}):
            for ok, mk in (("yes", "o"), ("no", "x"), ("untestable", "^")):
                sub = [r for r in sel if r["noise"] == noise and r["law_agrees"] == ok]
                if not sub:
                    continue
                x = np.array([r["mean_time"] for r in sub])
                y = np.array([r["predicted_mean_time"] for r in sub])
                xerr = np.vstack([x - [r["ci_low"] for r in sub],
                                  [r["ci_high"] for r in sub] - x]).clip(0)
                yerr = np.vstack([y - [r["predicted_ci_low"] for r in sub],
                                  [r["predicted_ci_high"] for r in sub] - y]).clip(0)
                xerr = np.where(np.isfinite(xerr), xerr, 0.0)
                yerr = np.where(np.isfinite(yerr), yerr, 0.0)
                ax.errorbar(x, y, xerr=xerr, yerr=yerr, fmt=mk, ms=4, capsize=1.5, lw=0.7,
                            label=f"{noise}: law {'agrees' if ok == 'yes' else ok}")
        xs = [r["mean_time"] for r in sel] + [r["predicted_mean_time"] for r in sel]
        lim = [min(xs) / 1.5, max(xs) * 1.5]
        ax.fill_between(lim, [v / 1.1 for v in lim], [v * 1.1 for v in lim], color="0.88",
                        lw=0, label="within 10 %")
        ax.plot(lim, lim, "k-", lw=0.7)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(lim)
        ax.set_ylim(lim)
        ax.set_xlabel("measured mean dwell time per visit (95 % CI)")
        ax.set_ylabel("predicted by the dwell-time law")
        n_ok = sum(r["law_agrees"] == "yes" for r in sel)
        n_t = sum(r["law_agrees"] in ("yes", "no") for r in sel)
        ax.set_title(f"{source} beta': law agrees in {n_ok}/{n_t} rows")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    out = os.path.join(out_dir, "dwell_law.png")
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _floats(text: str, name: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise params.ParameterError(name, text, "comma-separated numbers") from None
    if not vals or not all(math.isfinite(v) for v in vals):
        raise params.ParameterError(name, text, "comma-separated finite numbers")
    return vals


# Parameters that wip-montecarlo's own options set: a --set of one is refused, naming the option.
OWN_OPTIONS = {"observer.method": "--observer", "sensors.model": "--noise",
               "sensors.error_bound": "--levels", "dt": "--dt", "seed": "--seed"}


def run(args) -> int:
    """Run the grid that the parsed command line (wip_tools.montecarlo_cli) asks for."""
    from wip_core.harness.cli import load_config, output_folder

    try:
        for text in args.set:
            name = params.parse_override(text)[0]
            if name in OWN_OPTIONS:
                raise ValueError(f"--set {text}: wip-montecarlo sets {name} with "
                                 f"{OWN_OPTIONS[name]}; give it there")
        args.set.append(f"observer.method={args.observer}")
        cfg = load_config(args)
        noises = [ALIASES.get(n.strip(), n.strip()) for n in args.noise.split(",") if n.strip()]
        levels = _floats(args.levels, "--levels")
        dts = _floats(args.dt, "--dt")
        widths = _floats(args.widths, "--widths")
        if any(w <= 0 for w in widths):
            raise params.ParameterError("--widths", args.widths, "values > 0")
        if not 0 < args.conf < 1:
            raise params.ParameterError("--conf", args.conf, "a value in (0, 1)")
        if args.law_trajectories is None:
            args.law_trajectories = max(200, 4 * args.trajectories)
        if not args.no_law and args.law_trajectories < 2:
            raise params.ParameterError("--law-trajectories", args.law_trajectories,
                                        "an integer >= 2")
        output_folder(args.out_dir, "wip-montecarlo", "--out-dir", is_dir=True)
        cells, results, seconds, periods = run_grid(
            cfg, noises, levels, dts, widths, args.trajectories, args.duration, args.seed,
            args.chunk, args.lmax, args.backend, args.scheduler)
    except (params.ParameterError, ValueError, RuntimeError) as e:
        print(f"wip-montecarlo: {e}", file=sys.stderr)
        return 2
    law = None
    if not args.no_law:
        t0 = time.perf_counter()
        law = law_predictions(cfg, cells, widths, args.duration, args.law_trajectories,
                              args.law_seed, args.lmax, args.conf)
        print(f"wip-montecarlo: dwell-time law for {len(cells)} settings in "
              f"{time.perf_counter() - t0:.1f} s ({args.law_trajectories} reduced-model "
              "trajectories each)")
    rows = table_rows(cells, results, widths, args.conf, cfg.observer.method, law)
    path = os.path.join(args.out_dir, "montecarlo.csv")
    write_table(path, rows)
    print(f"wip-montecarlo: {len(cells)} settings x {args.trajectories} trajectories, "
          f"{periods} trajectory-periods in {seconds:.1f} s ({periods / seconds:.3g} /s)")
    print(markdown_table(rows, "true"))
    if law is not None:
        for source in ("true", "observed"):
            t = [r for r in rows if r["source"] == source and r["law_agrees"] in ("yes", "no")]
            ok = sum(r["law_agrees"] == "yes" for r in t)
            print(f"  law ({source} beta'): agrees in {ok}/{len(t)} testable rows")
    print(f"  wrote {path}")
    if not args.no_plots:
        for f in plot(cells, results, rows, widths, args.out_dir, args.lmax):
            print(f"  wrote {f}")
    return 0
