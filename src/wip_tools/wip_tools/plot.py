"""wip-plot: the paper's figures from a wip-simulate CSV, as PNG (viewing) and SVG (papers).

Figures (to --out-dir, default beside the CSV), each as <stem>_<name>.png and .svg:

* paper   the paper's two panels side by side: alpha(t), and the (beta, beta') loop;
* alpha   alpha(t) alone (samples the slip detector flagged shaded orange);
* phase   the (beta, beta') loop alone;
* error   observed minus true: alpha and beta' (only when the run has an estimate).

Observed is dashed vermillion, drawn over the true solid black (thinner, so both show);
the wheel's stops (it sticks: contact 0) and its reversals (beta' changes sign after a stop
or through zero) are marked and labelled with their t. wip-analyze draws the same figures
from a CSV or a bag (figures(), below) and adds the dwell histogram (dwell_figure()).
Every file written is printed with a one-line caption.
"""
from __future__ import annotations

import argparse
import csv
import os
import sys

import numpy as np

from wip_core.harness.cli import EXIT_CODES, output_folder

# High contrast on white (Okabe-Ito colours, safe for colour-blind readers).
TRUE_COLOR = "#1a1a1a"
OBS_COLOR = "#d55e00"
STOP_COLOR = "#0072b2"
REVERSAL_COLOR = "#009e73"
REFERENCE_COLOR = "#0072b2"
SLIP_COLOR = "tab:orange"
LAYER_COLOR = "#56b4e9"
BACKGROUND = "white"

# The lines' labels (legend entries; the figure tests look them up by these).
LABELS = {
    "alpha_true": "α true",
    "alpha_obs": "α observed",
    "loop_true": "(β, β') true",
    "loop_obs": "(β, β') observed",
    "stop": "stop (wheel sticks)",
    "reversal": "reversal",
    "alpha_err": "α observed − true",
    "beta_dot_err": "β' observed − true",
    "dwell_true": "true β'",
    "dwell_obs": "observed β'",
    "geometric": "geometric(1/2): paper, mean 2 dt",
}
MAX_ANNOTATED = 4           # at most this many events: their t beside each marker
T_LABEL = "t  [√(l/g)]"


def read_csv(path: str) -> dict[str, np.ndarray]:
    with open(path, encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ValueError(f"{path}: empty file")
    head, body = rows[0], rows[1:]
    for need in ("t", "alpha", "beta", "beta_dot"):
        if need not in head:
            raise ValueError(f"{path}: no column '{need}' (is it a wip-simulate CSV?)")
    try:
        data = np.array(body, dtype=float).reshape(len(body), len(head))
    except ValueError as e:
        raise ValueError(f"{path}: not a table of numbers ({e})") from None
    return {name: data[:, i] for i, name in enumerate(head)}


def has(d: dict, key: str) -> bool:
    return key in d and np.asarray(d[key]).size > 0 and bool(np.any(np.isfinite(d[key])))


def load_series(path: str) -> dict[str, np.ndarray]:
    """Read the series the figures, wip-analyze and wip-animate use from a wip-simulate CSV.

    t, alpha, beta, beta_dot and, where the CSV has them: alpha_obs, beta_obs, beta_dot_obs
    (the observer's, else the encoder's rate), obs_valid, contact, u, slip.
    """
    d = read_csv(path)
    out = {k: d[k] for k in ("t", "alpha", "beta", "beta_dot")}
    for name in ("alpha_obs", "obs_valid", "contact", "u", "slip"):
        if name in d:
            out[name] = d[name]
    for name in ("beta_dot_obs", "encoder_velocity"):
        if has(d, name):
            out["beta_dot_obs"] = d[name]
            break
    if has(d, "beta_obs"):
        out["beta_obs"] = d["beta_obs"]
    return out


def observed(d: dict, key: str) -> np.ndarray | None:
    """d[key] with the samples whose estimate was not used (obs_valid 0) as NaN; None: absent."""
    if not has(d, key):
        return None
    x = np.array(d[key], dtype=float)
    if "obs_valid" in d:
        x[np.asarray(d["obs_valid"]) == 0] = np.nan
    return x if np.any(np.isfinite(x)) else None


def events(d: dict) -> dict[str, np.ndarray]:
    """Sample indices of the wheel's stops and reversals (from the true state).

    With a contact column: a stop is the first sample of each run of contact 0 (stuck); a
    reversal is the first moving sample after a stop whose beta' has the sign opposite to
    the one before the stop, or a sample where the contact goes from +1 to -1 (or back)
    directly. Without one: a stop is where beta' reaches 0 or changes sign, a reversal where
    its sign changes across the stop.
    """
    bd = np.asarray(d["beta_dot"], dtype=float)
    n = bd.size
    if "contact" in d:
        c = np.asarray(d["contact"], dtype=float)
        still = c == 0
        sign = np.sign(c)
    else:
        still = bd == 0
        sign = np.sign(bd)
    stops, reversals = [], []
    last = 0.0          # sign of the last moving sample
    for i in range(n):
        if still[i]:
            if i > 0 and not still[i - 1]:
                stops.append(i)
            continue
        s = sign[i]
        if s != 0 and last != 0 and s != last:
            reversals.append(i)
            if "contact" not in d and i > 0 and not still[i - 1]:
                stops.append(i)         # crossed zero between two samples
        if s != 0:
            last = s
    return {"stop": np.array(sorted(stops), dtype=int),
            "reversal": np.array(reversals, dtype=int)}


def _finite(x, y):
    ok = np.isfinite(x) & np.isfinite(y)
    return np.asarray(x)[ok], np.asarray(y)[ok]


def _shade(ax, t, mask):
    start, label = None, "slip flagged (encoder distrusted)"
    for i, m in enumerate(mask):
        if m and start is None:
            start = t[i]
        if (not m or i == len(mask) - 1) and start is not None:
            ax.axvspan(start, t[i], color=SLIP_COLOR, alpha=0.2, lw=0, label=label)
            start, label = None, "_slip"


def _times(t, idx, most: int = 6) -> str:
    shown = ", ".join(f"{t[i]:.4g}" for i in idx[:most])
    return "t = " + shown + (", …" if idx.size > most else "")


def _mark(ax, x, y, ev, t, annotate=True, label=True):
    """Mark the stops and reversals at (x, y)[index], their t in the legend entry.

    With annotate (and at most MAX_ANNOTATED events in all) each marker also gets its t
    beside it, staggered (stops above, reversals below) so that nearby ones stay readable.
    """
    styles = (("stop", "o", STOP_COLOR, 1), ("reversal", "D", REVERSAL_COLOR, -1))
    few = ev["stop"].size + ev["reversal"].size <= MAX_ANNOTATED
    for kind, marker, color, up in styles:
        idx = ev[kind]
        if idx.size == 0:
            continue
        text = f"{LABELS[kind]} ({idx.size}): {_times(t, idx)}" if label else f"_{kind}"
        ax.plot(x[idx], y[idx], linestyle="none", marker=marker, ms=7, mfc=color, mec="white",
                mew=0.8, color=color, zorder=5, label=text)
        if not (annotate and few):
            continue
        for k, i in enumerate(idx):
            ax.annotate(f"t={t[i]:.4g}", (x[i], y[i]), xytext=(12 + 4 * k, up * (10 + 11 * k)),
                        textcoords="offset points", fontsize=7, color=color, zorder=6,
                        va="center", arrowprops={"arrowstyle": "-", "color": color, "lw": 0.5})


def _style(ax, title, xlabel, right=False):
    """Title, x label, grid and the legend outside the axes (it hides no data).

    The legend goes under the x label, or with right to the right of the axes.
    """
    ax.set_facecolor(BACKGROUND)
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    if xlabel:
        ax.set_xlabel(xlabel)
    if right:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    else:
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.13), ncol=2, fontsize=7,
                  frameon=False)


def alpha_panel(ax, d: dict, ev: dict) -> None:
    """alpha(t): true solid black, observed dashed vermillion on top, stops and reversals."""
    t = d["t"]
    if has(d, "slip") and np.any(d["slip"] > 0):
        _shade(ax, t, d["slip"] > 0)
    ax.plot(t, d["alpha"], color=TRUE_COLOR, lw=2.0, label=LABELS["alpha_true"], zorder=2)
    a = observed(d, "alpha_obs")
    if a is not None:
        ax.plot(*_finite(t, a), color=OBS_COLOR, lw=0.9, ls=(0, (4, 3)),
                label=LABELS["alpha_obs"], zorder=3)
    _mark(ax, t, d["alpha"], ev, t, annotate=False)
    ax.set_ylabel("α  [rad]")
    _style(ax, "pendulum angle α(t): observed against true", T_LABEL)


def _loop_lines(ax, d: dict, bd_obs, label: bool = True) -> None:
    ax.plot(d["beta"], d["beta_dot"], color=TRUE_COLOR, lw=2.0, zorder=2,
            label=LABELS["loop_true"] if label else "_true")
    if bd_obs is not None:
        b = d["beta_obs"] if has(d, "beta_obs") else d["beta"]
        ax.plot(*_finite(b, bd_obs), color=OBS_COLOR, lw=0.9, ls=(0, (4, 3)), zorder=3,
                label=LABELS["loop_obs"] if label else "_observed")


# Lower-left corner of an INSET x INSET inset. The inset's own tick labels go left of and below
# it: from the axes' left and lower edges they keep clear of the main axes' tick labels.
INSET = 0.36
CORNERS = {"upper right": (0.62, 0.62), "upper left": (0.13, 0.62), "lower left": (0.13, 0.13),
           "lower right": (0.62, 0.13)}


def _emptiest_corners(ax, x, y) -> list[str]:
    """Rank the axes' corners (for an inset), fewest of the points (x, y) first."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    fx, fy = (np.asarray(x) - x0) / (x1 - x0), (np.asarray(y) - y0) / (y1 - y0)
    load = {k: int(np.sum((fx > cx - 0.02) & (fx < cx + 0.4) & (fy > cy - 0.02)
                          & (fy < cy + 0.4))) for k, (cx, cy) in CORNERS.items()}
    return sorted(CORNERS, key=lambda k: load[k])


def _zoom_window(d: dict, ev: dict):
    """((x0, x1), (y0, y1)) around the stops and reversals, or None when they fill the plot."""
    idx = np.concatenate([ev["stop"], ev["reversal"]])
    if idx.size == 0:
        return None
    b, bd = np.asarray(d["beta"]), np.asarray(d["beta_dot"])
    span_b, span_bd = np.ptp(b) or 1.0, np.ptp(bd) or 1.0
    eb, ebd = b[idx], bd[idx]
    pad_b = max(0.3 * np.ptp(eb), 0.002 * span_b, 1e-6)
    pad_bd = max(0.3 * np.ptp(ebd), 0.08 * span_bd)
    win = ((eb.min() - pad_b, eb.max() + pad_b), (ebd.min() - pad_bd, ebd.max() + pad_bd))
    small = (win[0][1] - win[0][0] < 0.25 * span_b) and (win[1][1] - win[1][0] < 0.5 * span_bd)
    return win if small else None


def phase_panel(ax, d: dict, ev: dict, layer: float | None = None) -> None:
    """Draw the (beta, beta') loop: true, observed on top, stops and reversals with their t.

    When the stops lie in a small part of the loop, an inset zooms on them, in the corner
    with the fewest samples.
    """
    if layer:
        ax.axhspan(-layer, layer, color=LAYER_COLOR, alpha=0.25, lw=0,
                   label=f"layer |β'| < {layer:g}")
    ax.axhline(0.0, color="0.6", lw=0.5, zorder=1)
    bd_obs = observed(d, "beta_dot_obs")
    _loop_lines(ax, d, bd_obs)
    win = _zoom_window(d, ev)
    _mark(ax, d["beta"], d["beta_dot"], ev, d["t"], annotate=win is None)
    ax.set_ylabel("β'  [1/√(l/g)]")
    _style(ax, "wheel (β, β') hysteresis loop", "β  [rad]")
    if win is None:
        return
    ins = ax.inset_axes([*CORNERS[_emptiest_corners(ax, d["beta"], d["beta_dot"])[0]],
                         INSET, INSET])
    if layer:
        ins.axhspan(-layer, layer, color=LAYER_COLOR, alpha=0.25, lw=0)
    ins.axhline(0.0, color="0.6", lw=0.5, zorder=1)
    _loop_lines(ins, d, bd_obs, label=False)
    _mark(ins, d["beta"], d["beta_dot"], ev, d["t"], label=False)
    ins.set_xlim(*win[0])
    ins.set_ylim(*win[1])
    ins.set_facecolor(BACKGROUND)
    ins.tick_params(labelsize=6)
    ins.text(0.02, 0.97, "near the stops", transform=ins.transAxes, fontsize=7, va="top")
    ax.indicate_inset_zoom(ins, edgecolor="0.4")


def _new_figure(figsize, nrows=1, ncols=1, **kw):
    from matplotlib.figure import Figure
    fig = Figure(figsize=figsize, facecolor=BACKGROUND, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **kw)
    return fig, axes


def _count(ev) -> str:
    ns, nr = ev["stop"].size, ev["reversal"].size
    if ns + nr == 0:
        return "no stops or reversals (the wheel never sticks)"
    return (f"{ns} stop{'s' * (ns != 1)} and {nr} reversal{'s' * (nr != 1)} marked, "
            "their t in the legend")


def paper_figure(d: dict, layer: float | None = None):
    """(Figure, caption): the paper's two panels side by side."""
    ev = events(d)
    fig, ax = _new_figure((13, 4.8), 1, 2)
    alpha_panel(ax[0, 0], d, ev)
    phase_panel(ax[0, 1], d, ev, layer)
    return fig, ("the paper's two panels: alpha(t) and the (beta, beta') loop, observed "
                 f"(dashed vermillion) against true (solid black); {_count(ev)}")


def alpha_figure(d: dict):
    ev = events(d)
    fig, ax = _new_figure((9, 4.2))
    alpha_panel(ax[0, 0], d, ev)
    slip = "; slip-flagged samples shaded orange" if has(d, "slip") and np.any(d["slip"] > 0) \
        else ""
    return fig, ("alpha(t): observed (dashed vermillion) over true (solid black); "
                 f"{_count(ev)}{slip}")


def phase_figure(d: dict, layer: float | None = None):
    ev = events(d)
    fig, ax = _new_figure((7, 5.6))
    phase_panel(ax[0, 0], d, ev, layer)
    band = f"; |beta'| < {layer:g} shaded" if layer else ""
    return fig, f"the (beta, beta') loop, observed against true; {_count(ev)}{band}"


def error_figure(d: dict):
    """(Figure, caption) of observed minus true for alpha and beta'; None without an estimate."""
    t = d["t"]
    pairs = [(key, observed(d, obs)) for key, obs in (("alpha", "alpha_obs"),
                                                      ("beta_dot", "beta_dot_obs"))]
    pairs = [(k, x) for k, x in pairs if x is not None]
    if not pairs:
        return None
    fig, axes = _new_figure((9, 2.4 * len(pairs) + 0.6), len(pairs), 1, sharex=True)
    parts = []
    for ax, (key, x) in zip(axes[:, 0], pairs):
        e = x - d[key]
        ok = np.isfinite(e)
        rms, peak = float(np.sqrt(np.mean(e[ok] ** 2))), float(np.max(np.abs(e[ok])))
        name = "alpha" if key == "alpha" else "beta_dot"
        ax.axhline(0.0, color="0.5", lw=0.6, zorder=1)
        ax.plot(t[ok], e[ok], color=OBS_COLOR, lw=0.8, label=LABELS[f"{name}_err"], zorder=2)
        ax.set_ylabel("α error  [rad]" if key == "alpha" else "β' error")
        _style(ax, f"{LABELS[name + '_err']}: rms {rms:.3g}, max |·| {peak:.3g}", None,
               right=True)
        parts.append(f"{'alpha' if key == 'alpha' else 'beta_dot'} rms {rms:.3g} "
                     f"max {peak:.3g}")
    axes[-1, 0].set_xlabel(T_LABEL)
    return fig, "observed minus true: " + ", ".join(parts) + " (samples with a used estimate)"


def dwell_figure(rows, width: float):
    """(Figure, caption): samples per visit to |beta'| < width, true and observed, as bars.

    The paper's geometric(1/2) is drawn over the range of the bars only, and the log y axis
    spans the data's bars (not the reference's tail).
    """
    from wip_core.analysis import dwell

    fig, axes = _new_figure((7, 4.4))
    ax = axes[0, 0]
    sel = [r for r in rows if r["width"] == width and r["lengths"]]
    shift = {1: (0.0,), 2: (-0.2, 0.2)}.get(len(sel), tuple(np.linspace(-0.3, 0.3, len(sel))))
    bar_w = 0.8 / max(len(sel), 1)
    heights, nmax, counts = [], 1, []
    for r, dx in zip(sel, shift):
        n, pmf = dwell.length_pmf(r["lengths"])
        keep = pmf > 0
        nmax = max(nmax, int(n.max()))
        color = TRUE_COLOR if r["source"] == "true" else OBS_COLOR
        ax.bar(n[keep] + dx, pmf[keep], width=bar_w, color=color, edgecolor="white", lw=0.4,
               label=f"{LABELS['dwell_' + ('true' if r['source'] == 'true' else 'obs')]} "
                     f"({r['visits']} visits)", zorder=3)
        heights.extend(pmf[keep])
        counts.append(f"{r['source']} {r['visits']}")
    ax.set_yscale("log")
    if heights:
        hi, lo = max(heights), min(heights)
        ylim = (max(lo / 2.0, hi * 2e-6), min(hi * 2.0, 1.5))
    else:
        ylim = (1e-3, 1.5)
        ax.text(0.5, 0.5, f"no visits to |β'| < {width:g}", transform=ax.transAxes,
                ha="center", va="center")
    n = np.arange(1, nmax + 2)
    g = dwell.geometric_pmf(n, 0.5)
    keep = g >= ylim[0]
    ax.plot(n[keep], g[keep], color=REFERENCE_COLOR, ls="--", lw=1.2, marker="o", ms=3.5,
            label=LABELS["geometric"], zorder=4)
    ax.set_ylim(*ylim)
    # The outermost bars whole, with a margin that stays visible on a long axis.
    right = nmax + max(shift, default=0.0) + bar_w / 2 if heights else 10.0
    ax.set_xlim(0.4, right + max(0.2, 0.02 * right))
    ax.set_ylabel("P(n)")
    _style(ax, "visit lengths against the paper's geometric(1/2)",
           f"samples per visit to |β'| < {width:g}")
    ax.grid(alpha=0.3, which="both")
    return fig, (f"samples per visit to |beta'| < {width:g} ({', '.join(counts) or 'no visits'}) "
                 "against geometric(1/2); log y axis on the data's range")


def figures(d: dict, layer: float | None = None) -> list[tuple[str, object, str]]:
    """(name, Figure, caption) of the run's figures: paper, alpha, phase and error."""
    out = [("paper", *paper_figure(d, layer)), ("alpha", *alpha_figure(d)),
           ("phase", *phase_figure(d, layer))]
    err = error_figure(d)
    if err is not None:
        out.append(("error", *err))
    return out


FORMATS = ("png", "svg")


def save(figs, stem: str, out_dir: str, formats=FORMATS) -> list[tuple[str, str]]:
    """Write each (name, Figure, caption) as <stem>_<name>.<format>; (path, caption) each."""
    os.makedirs(out_dir, exist_ok=True)
    written = []
    for name, fig, caption in figs:
        for fmt in formats:
            path = os.path.join(out_dir, f"{stem}_{name}.{fmt}")
            fig.savefig(path, dpi=120, facecolor=BACKGROUND)
            written.append((path, caption))
    return written


def plot(path: str, out_dir: str) -> list[tuple[str, str]]:
    d = load_series(path)
    if d["t"].size < 2:
        raise ValueError(f"{path}: {d['t'].size} samples; need at least 2")
    stem = os.path.splitext(os.path.basename(path))[0]
    return save(figures(d), stem, out_dir)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="wip-plot", description=__doc__, epilog=EXIT_CODES,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("csv", help="CSV written by wip-simulate")
    ap.add_argument("--out-dir", default=None,
                    help="folder for the figures (default: beside the CSV)")
    args = ap.parse_args(argv)
    try:
        if args.out_dir:
            output_folder(args.out_dir, "wip-plot", "--out-dir", is_dir=True)
        files = plot(args.csv, args.out_dir or os.path.dirname(os.path.abspath(args.csv)))
    except (OSError, ValueError) as e:
        print(f"wip-plot: {e}", file=sys.stderr)
        return 2
    for f, caption in files:
        print(f"wip-plot: wrote {f}: {caption}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
