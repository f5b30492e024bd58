r"""The closing summary of ./run-demo.sh: what the demo showed, in words, and where its files are.

Reads the demo's bag (/wip/true_state: where the wheel stopped and whether it reversed, how
far the pendulum leaned; the message counts, /wip/markers among them) and the Monte Carlo's
CSV (the verdicts on the paper's 2 dt, true beta'), prints the summary and writes it to
OUT_DIR/summary.txt.

    python -m wip_tools.demo_summary --bag out/demo/bag --out-dir out/demo \
        --mc out/demo/mc/montecarlo.csv --set observer.method=inversion --set ros.markers_hz=10

A stop is the wheel sticking (contact 0) after it moved, or its rolling direction flipping
from one sample to the next; it reverses when it moves off in the other direction.
"""
from __future__ import annotations

import argparse
import csv
import os
import sys
import textwrap
from dataclasses import dataclass

import numpy as np

from wip_core import params
from wip_core.harness.cli import default_config
from wip_ros import ros_params

NOISE_WORDS = {"paper_relative": "relative errors", "paper_relative_all": "relative errors "
               "(every channel)", "paper_additive": "additive errors", "ideal": "no errors"}


@dataclass(frozen=True)
class Stop:
    t: float                    # model time the wheel stopped
    restart: float | None       # model time it moved again (None: still stuck at the end)
    before: int                 # direction before (+1 forwards, -1 backwards)
    after: int                  # direction after (0: still stuck at the end)

    @property
    def reversed(self) -> bool:
        return self.after == -self.before

    def words(self) -> str:
        way = {1: "forwards", -1: "backwards"}
        if self.restart is None:
            return f"stops at t = {self.t:.1f} and is still stuck at the end of the run"
        stuck = self.restart - self.t
        held = f" (stuck for {stuck:.1f})" if stuck > 0 else ""
        if self.reversed:
            return (f"stops at t = {self.t:.1f}{held} and reverses: it rolls {way[self.after]} "
                    f"from t = {self.restart:.1f}")
        return (f"stops at t = {self.t:.1f}{held} and rolls on {way[self.after]} from "
                f"t = {self.restart:.1f}")


def wheel_stops(t, contact) -> list[Stop]:
    """Return the wheel's stops from the contact mode per sample (-1, 0, +1)."""
    t = np.asarray(t, dtype=float)
    c = np.rint(np.asarray(contact, dtype=float)).astype(int)
    stops = []
    moving = 0                   # direction of the last moving sample
    i = 0
    while i < c.size:
        if c[i] == 0:
            j = i
            while j < c.size and c[j] == 0:
                j += 1
            if moving:
                after = int(c[j]) if j < c.size else 0
                stops.append(Stop(float(t[i]), float(t[j]) if j < c.size else None, moving,
                                  after))
            if j < c.size:
                moving = int(c[j])
            i = j
            continue
        if moving and c[i] == -moving:         # rolled straight into the other direction
            stops.append(Stop(float(t[i]), float(t[i]), moving, int(c[i])))
        moving = int(c[i])
        i += 1
    return stops


def bag_counts(bag: str) -> dict[str, int]:
    from rosbags.rosbag2 import Reader
    with Reader(bag) as r:
        return {c.topic: c.msgcount for c in r.connections}


def mc_rows(path: str, source: str = "true") -> list[dict]:
    with open(path, encoding="utf-8") as fh:
        return [r for r in csv.DictReader(fh) if r["source"] == source]


def mc_lines(rows: list[dict]) -> list[str]:
    """Return the verdict rows and, per noise model, how many testable rows agree with 2 dt."""
    lines = []
    for r in rows:
        law = r.get("law_agrees", "")
        law_txt = f"; the dwell-time law predicts {float(r['predicted_mean_time']):.4g} " \
                  f"({'agrees' if law == 'yes' else law})" if law in ("yes", "no") else ""
        lines.append(f"    {r['noise']} b = {float(r['level']):g}, dt = {float(r['dt']):g}, "
                     f"w = {float(r['width']):g} (fallen {r['fallen']}/{r['trajectories']}): "
                     f"{r['verdict']}{law_txt}")
    for noise in dict.fromkeys(r["noise"] for r in rows):
        sel = [r for r in rows if r["noise"] == noise]
        testable = [r for r in sel if r["agrees"] in ("yes", "no")]
        yes = [r for r in testable if r["agrees"] == "yes"]
        name = NOISE_WORDS.get(noise, noise)
        if not testable:
            lines.append(f"  => {name}: nothing testable (too few visits)")
        elif not yes:
            lines.append(f"  => {name}: 2 dt fails in all {len(testable)} testable rows (the "
                         f"mean dwell is {min(float(r['ratio_to_2dt']) for r in testable):.3g}"
                         f" to {max(float(r['ratio_to_2dt']) for r in testable):.3g} x 2 dt)")
        else:
            where = ", ".join(f"b = {float(r['level']):g}, dt = {float(r['dt']):g}, "
                              f"w = {float(r['width']):g}" for r in yes)
            lines.append(f"  => {name}: 2 dt holds in {len(yes)} of {len(testable)} testable "
                         f"rows ({where}), fails in the others: it depends on b, dt and w")
    return lines


def summary(bag: str, mc: str | None, out_dir: str, cfg: params.Config, trace: str | None = None,
            extra_files=()) -> str:
    cfg = params.config(cfg)
    from .analyze import load_bag
    d = load_bag(bag, cfg)
    counts = bag_counts(bag)
    t = d["t"]
    lines = ["", "=" * 78, "What the demo showed", "=" * 78]
    sensors = cfg.sensors.model
    lines.append(
        f"The paper's observed closed loop over DDS: plant, observer and PID as three "
        f"processes in lockstep; the paper's parameters, sensors '{sensors}' with errors "
        f"uniform in +-{cfg.sensors.error_bound:g}, observer '{cfg.observer.method}'; "
        f"t = {t[0]:g} to {t[-1]:g} ({t.size} samples, dt = {cfg.dt:g}), recorded to {bag}.")
    stops = wheel_stops(t, d["contact"]) if "contact" in d else []
    lines.append("From the bag's /wip/true_state:")
    if not stops:
        lines.append(f"  the wheel never stops in t <= {t[-1]:g} (the paper's first stop is "
                     "near t = 523)")
    for k, s in enumerate(stops, 1):
        lines.append(f"  stop {k}: the wheel {s.words()}")
    rev = sum(s.reversed for s in stops)
    lines.append(f"  {len(stops)} stop(s), {rev} reversal(s); the pendulum stays up: "
                 f"max |alpha| = {np.max(np.abs(d['alpha'])):.3g} rad"
                 + (f", observed alpha within {np.nanmax(np.abs(d['alpha_obs'] - d['alpha'])):.2g}"
                    " rad of the true one" if "alpha_obs" in d else ""))
    mk = counts.get("/wip/markers", 0)
    lines.append(f"  /wip/markers: {mk} MarkerArrays of the robot (ros.markers_hz = "
                 f"{cfg.ros.markers_hz:g} per s of plant time): open the bag in Foxglove "
                 "with docs/foxglove-layout.json (docs/recording.md)" if mk else
                 "  /wip/markers: not recorded (ros.markers_hz = 0)")
    if mc and os.path.exists(mc):
        rows = mc_rows(mc)
        n = rows[0]["trajectories"] if rows else "0"
        lines.append(f"Monte Carlo (wip-montecarlo, {n} trajectories per setting, true beta'): "
                     "is the mean time near the upright 2 dt?")
        lines += mc_lines(rows)
    files = [(bag, "the MCAP bag (every suite topic; Foxglove, wip-play, wip-analyze)")]
    if trace:
        files.append((trace, "the plant's trace, one row per control period"))
    known = {"bag_paper.png": "the paper's two panels: alpha(t), the (beta, beta') loop",
             "bag_alpha.png": "alpha true vs observed",
             "bag_phase.png": "the (beta, beta') loop",
             "bag_error.png": "observed minus true",
             "bag_dwell.png": "visit lengths near the upright vs geometric(1/2)",
             "wip.gif": "the animation (wip-animate)"}
    present = sorted(f for f in os.listdir(out_dir) if f.endswith((".png", ".gif")))
    for f in sorted(present, key=lambda f: (list(known).index(f) if f in known else 99, f)):
        files.append((os.path.join(out_dir, f), known.get(f, "figure (.svg beside it)")))
    if mc and os.path.exists(mc):
        files.append((os.path.dirname(mc) + os.sep, "the Monte Carlo CSV and its plots"))
    files += list(extra_files)
    files.append(("docs/foxglove-layout.json", "the Foxglove layout (3D robot, alpha, torque, "
                  "beta')"))
    out = []
    for line in lines:
        indent = " " * (len(line) - len(line.lstrip(" ")))
        out.append(textwrap.fill(line, 98, subsequent_indent=indent + "    ",
                                 break_on_hyphens=False, break_long_words=False))
    out.append("Files:")
    out += [f"  {f:<34} {what}" for f, what in files]
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m wip_tools.demo_summary", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bag", required=True)
    ap.add_argument("--mc", default=None, help="wip-montecarlo's montecarlo.csv")
    ap.add_argument("--trace", default=None, help="the plant's trace CSV, listed if given")
    ap.add_argument("--out-dir", required=True)
    ap.add_argument("--file", action="append", default=[], metavar="PATH=WHAT",
                    help="another file to list (repeatable)")
    ap.add_argument("--config", default=None)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="the run's parameter overrides (as given to wip-bringup)")
    args = ap.parse_args(argv)
    try:
        cfg = ros_params.typed(ros_params.load(args.config or default_config(),
                                               args.set))       # with the run's ros.*
    except params.ParameterError as e:
        print(f"demo_summary: {e}", file=sys.stderr)
        return 2
    extra = [tuple(f.split("=", 1)) for f in args.file if "=" in f]
    text = summary(args.bag, args.mc, args.out_dir, cfg, args.trace, extra)
    print(text, flush=True)
    with open(os.path.join(args.out_dir, "summary.txt"), "w", encoding="utf-8") as fh:
        fh.write(text.lstrip("\n") + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
