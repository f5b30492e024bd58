"""wip-plot: PNGs of alpha(t) and of the (beta, beta') phase plane from a wip-simulate CSV."""
from __future__ import annotations

import argparse
import csv
import os
import sys

import numpy as np


def read_csv(path: str) -> dict[str, np.ndarray]:
    with open(path, encoding="utf-8") as fh:
        rows = list(csv.reader(fh))
    if not rows:
        raise ValueError(f"{path}: empty file")
    head, body = rows[0], rows[1:]
    for need in ("t", "alpha", "beta", "beta_dot"):
        if need not in head:
            raise ValueError(f"{path}: no column '{need}' (is it a wip-simulate CSV?)")
    data = np.array(body, dtype=float).reshape(len(body), len(head))
    return {name: data[:, i] for i, name in enumerate(head)}


def plot(path: str, out_dir: str) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = read_csv(path)
    os.makedirs(out_dir, exist_ok=True)
    stem = os.path.splitext(os.path.basename(path))[0]
    written = []

    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(d["t"], d["alpha"], lw=1.0, label="alpha (true)")
    if "alpha_obs" in d and not np.array_equal(d["alpha_obs"], d["alpha"]):
        ax.plot(d["t"], d["alpha_obs"], lw=0.6, alpha=0.8, label="alpha (observed)")
    if "slip" in d:
        _shade(ax, d["t"], d["slip"] > 0)
    ax.set_xlabel("t  [sqrt(l/g)]")
    ax.set_ylabel("alpha  [rad]")
    ax.set_title("pendulum angle")
    ax.legend(loc="upper right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = os.path.join(out_dir, f"{stem}_alpha.png")
    fig.savefig(out, dpi=120)
    plt.close(fig)
    written.append(out)

    fig, ax = plt.subplots(figsize=(6, 5))
    ax.plot(d["beta"], d["beta_dot"], lw=0.8, color="0.2")
    if "contact" in d:
        stuck = d["contact"] == 0
        ax.plot(d["beta"][stuck], d["beta_dot"][stuck], ".", ms=3, color="tab:red",
                label="wheel stuck")
        ax.legend(loc="upper right")
    ax.axhline(0.0, color="0.6", lw=0.5)
    ax.set_xlabel("beta  [rad]")
    ax.set_ylabel("beta'  [1/sqrt(l/g)]")
    ax.set_title("wheel phase plane (hysteresis loop)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    out = os.path.join(out_dir, f"{stem}_phase.png")
    fig.savefig(out, dpi=120)
    plt.close(fig)
    written.append(out)
    return written


def _shade(ax, t, mask):
    start = None
    for i, m in enumerate(mask):
        if m and start is None:
            start = t[i]
        if (not m or i == len(mask) - 1) and start is not None:
            ax.axvspan(start, t[i], color="tab:orange", alpha=0.2, lw=0)
            start = None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="wip-plot", description=__doc__)
    ap.add_argument("csv", help="CSV written by wip-simulate")
    ap.add_argument("--out-dir", default=None,
                    help="folder for the PNGs (default: beside the CSV)")
    args = ap.parse_args(argv)
    try:
        files = plot(args.csv, args.out_dir or os.path.dirname(os.path.abspath(args.csv)))
    except (OSError, ValueError) as e:
        print(f"wip-plot: {e}", file=sys.stderr)
        return 2
    for f in files:
        print(f"wip-plot: wrote {f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
