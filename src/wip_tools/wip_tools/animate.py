"""wip-animate: the wheel and the pendulum rolling on the surface z(beta), from a CSV or a bag.

Input: a wip-simulate CSV, or a rosbag2 bag folder with /wip/true_state (read as wip-analyze
reads it; the torque is the true state's u, else /wip/effort_controller/commands).
Geometry from --config / --set: wheel radius r = wheel_radius [m], pendulum length
l = r / rho; the wheel's contact point moves r*beta along the surface, whose inclination is
z(beta) (surface.kind constant / sinusoid / piecewise, as the plant integrates it), and the
pendulum leans alpha from the vertical (alpha > 0: forward, +x). A spoke turns with beta.
Each frame shows t (model units and seconds), the torque u (a strip chart of u(t) with the
frame's instant), and the contact: "rolling" or "stuck" (the wheel drawn blue) as the
plant's contact column reports it; --stops adds a frame at each stop the stride skips.

Writes a GIF (--out, default <stem>.gif beside the input) and, with --mp4, an MP4 too when
ffmpeg is on PATH. Prints each file written with its frame count.
"""
from __future__ import annotations

import argparse
import math
import os
import shutil
import subprocess
import sys

import numpy as np

from wip_core import params
from wip_core.harness.cli import EXIT_CODES

DEFAULT_FRAMES = 200        # frames when neither --every nor --frames is given
RULER = 0.05                # [m] of path between the dots on the ground
ROLL_COLOR, STUCK_COLOR = "#d9d9d9", "#56b4e9"
TEXT_COLOR, STUCK_TEXT = "#1a1a1a", "#0072b2"
GROUND_COLOR, GROUND_FILL = "#6b4e2e", "#eadbc8"
ROD_COLOR, BOB_COLOR = "#1a1a1a", "#d55e00"
CONTACT_TEXT = {-1: "rolling backward", 0: "stuck", 1: "rolling forward"}


def surface_z(cfg: params.Config, beta) -> np.ndarray:
    """Return the inclination z(beta) [rad] for an array of beta, as kernel.surface_z does."""
    cfg = params.config(cfg)
    from wip_core.dynamics import kernel
    from wip_core.dynamics.model import surface_arrays

    kind, par = surface_arrays(cfg)
    b = np.asarray(beta, dtype=float)
    if kind == kernel.Z_CONSTANT:
        return np.full(b.shape, par[0])
    if kind == kernel.Z_SINUSOID:
        return par[0] + par[1] * np.sin(par[2] * b + par[3])
    n = int(par[0])
    breaks, values = par[1:n], par[n:2 * n]
    return values[np.searchsorted(breaks, b, side="right")]


def surface_path(cfg: params.Config, lo: float,
                 hi: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(beta, x, y) of the contact point for beta in [lo, hi]: r*beta of arc along z(beta).

    x = integral of r cos z dbeta, y = integral of r sin z dbeta, both 0 at beta = 0.
    """
    cfg = params.config(cfg)
    r = cfg.wheel_radius
    k = abs(cfg.surface.wavenumber) if cfg.surface.kind == "sinusoid" else 0.0
    step = min(0.02, 0.2 / k) if k > 0 else 0.02
    n = int(min(max((hi - lo) / step, 2), 400_000)) + 1
    beta = np.linspace(min(lo, 0.0), max(hi, 0.0), n)
    z = surface_z(cfg, beta)
    db = np.diff(beta)
    x = np.concatenate(([0.0], np.cumsum(0.5 * (np.cos(z[1:]) + np.cos(z[:-1])) * db))) * r
    y = np.concatenate(([0.0], np.cumsum(0.5 * (np.sin(z[1:]) + np.sin(z[:-1])) * db))) * r
    return beta, x - np.interp(0.0, beta, x), y - np.interp(0.0, beta, y)


def frame_indices(t: np.ndarray, start=None, end=None, every=None, frames=None,
                  contact=None) -> np.ndarray:
    """Pick the samples drawn: those in [start, end], every N-th or N evenly spaced.

    With contact: also the first sample of each stop (a run of contact 0) that no frame
    falls in, so that the sticking shows at any stride.
    """
    lo = -math.inf if start is None else start
    hi = math.inf if end is None else end
    sel = np.flatnonzero((t >= lo - 1e-9) & (t <= hi + 1e-9))
    if sel.size == 0:
        raise ValueError(f"no samples in the window t = {start}..{end} "
                         f"(the run spans {t[0]:g}..{t[-1]:g})")
    if frames:
        k = np.unique(np.round(np.linspace(0, sel.size - 1, min(frames, sel.size))).astype(int))
        idx = sel[k]
    else:
        idx = sel[::every or max(1, math.ceil(sel.size / DEFAULT_FRAMES))]
    if contact is None:
        return idx
    stuck = np.concatenate(([False], np.asarray(contact)[sel] == 0, [False])).astype(np.int8)
    starts, ends = np.flatnonzero(np.diff(stuck) == 1), np.flatnonzero(np.diff(stuck) == -1)
    shown = np.zeros(t.size, dtype=bool)
    shown[idx] = True
    extra = [sel[a] for a, b in zip(starts, ends) if not shown[sel[a]:sel[b - 1] + 1].any()]
    return np.union1d(idx, np.array(extra, dtype=int))


def load(path: str, cfg: params.Config) -> dict[str, np.ndarray]:
    """t, alpha, beta, beta_dot and, where recorded, u and contact, from a CSV or a bag."""
    cfg = params.config(cfg)
    from . import analyze

    if not os.path.exists(path):
        raise ValueError(f"{path}: no such file or folder")
    d = analyze.load_bag(path, cfg) if os.path.isdir(path) else analyze.load_csv(path)
    if d["t"].size < 1:
        raise ValueError(f"{path}: no samples")
    return d


class Scene:
    """The figure: the wheel and pendulum on the surface, and the torque strip below."""

    def __init__(self, d: dict, idx: np.ndarray, cfg: params.Config, dpi: float):
        cfg = params.config(cfg)
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.patches import Circle, Polygon

        self.d, self.cfg = d, cfg
        self.r = r = cfg.wheel_radius
        self.length = r / cfg.rho
        self.T = cfg.T
        self.half_w = self.length + 2.5 * r
        self.below, self.above = 2.5 * r, self.length + 2.0 * r
        b = d["beta"][idx]
        margin = self.half_w / r + 1.0
        self.sb, self.sx, self.sy = surface_path(cfg, float(b.min()) - margin,
                                                 float(b.max()) + margin)
        z = surface_z(cfg, d["beta"])
        px, py = np.interp(d["beta"], self.sb, self.sx), np.interp(d["beta"], self.sb, self.sy)
        self.cx, self.cy = px - r * np.sin(z), py + r * np.cos(z)
        self.u = d["u"] if "u" in d else np.zeros_like(d["t"])
        self.contact = d["contact"] if "contact" in d else None
        dts = np.diff(d["t"][idx])
        step = float(dts.min()) if dts.size else 1.0
        # enough decimals that consecutive frames differ (a GIF merges identical ones)
        self.decimals = max(2, math.ceil(-math.log10(step) - 1e-6) + 1) if step > 0 else 6

        self.fig = fig = Figure(figsize=(7.0, 5.2), dpi=dpi, facecolor="white")
        self.canvas = FigureCanvasAgg(fig)
        gs = fig.add_gridspec(2, 1, height_ratios=(4, 1), left=0.1, right=0.97, top=0.95,
                              bottom=0.1, hspace=0.3)
        self.ax = ax = fig.add_subplot(gs[0])
        ax.set_aspect("equal", adjustable="box")
        # no tick labels (redrawn each frame they would double the cost): a ruler on the
        # ground every RULER m of path shows the motion, a bar the scale
        ax.set_xticks([])
        ax.set_yticks([])
        self.ground = Polygon(np.zeros((3, 2)), closed=True, fc=GROUND_FILL, ec="none",
                              zorder=1)
        ax.add_patch(self.ground)
        (self.surface,) = ax.plot([], [], color=GROUND_COLOR, lw=2.0, zorder=2,
                                  label="surface z(β)")
        arc = np.concatenate(([0.0], np.cumsum(np.hypot(np.diff(self.sx), np.diff(self.sy)))))
        arc -= np.interp(0.0, self.sb, arc)
        marks = np.arange(math.ceil(arc[0] / RULER), math.floor(arc[-1] / RULER) + 1) * RULER
        self.rx, self.ry = np.interp(marks, arc, self.sx), np.interp(marks, arc, self.sy)
        (self.ruler,) = ax.plot([], [], linestyle="none", marker="o", ms=2.5, color=GROUND_COLOR,
                                zorder=2)
        bar = 0.1 if self.length < 2.0 else 10 ** math.floor(math.log10(self.length))
        ax.plot([0.75, 0.75 + bar / (2 * self.half_w)], [0.04, 0.04], color=TEXT_COLOR, lw=2,
                transform=ax.transAxes, zorder=7)
        ax.text(0.75, 0.06, f"{bar:g} m", transform=ax.transAxes, fontsize=8, zorder=7)
        self.wheel = Circle((0, 0), r, fc=ROLL_COLOR, ec=TEXT_COLOR, lw=1.5, zorder=3)
        ax.add_patch(self.wheel)
        (self.spoke,) = ax.plot([], [], color=TEXT_COLOR, lw=1.5, zorder=4)
        (self.rod,) = ax.plot([], [], color=ROD_COLOR, lw=3.0, solid_capstyle="round",
                              zorder=5)
        self.bob = Circle((0, 0), 0.5 * r, fc=BOB_COLOR, ec=TEXT_COLOR, lw=1.0, zorder=6)
        ax.add_patch(self.bob)
        kw = {"transform": ax.transAxes, "fontsize": 9, "va": "top", "family": "monospace"}
        self.t_text = ax.text(0.02, 0.97, "", color=TEXT_COLOR, **kw)
        self.u_text = ax.text(0.02, 0.90, "", color=TEXT_COLOR, **kw)
        self.state_text = ax.text(0.02, 0.83, "", color=TEXT_COLOR, **kw)
        self.angle_text = ax.text(0.98, 0.97, "", color=TEXT_COLOR, ha="right",
                                  **{k: v for k, v in kw.items() if k != "ha"})

        self.ax_u = au = fig.add_subplot(gs[1])
        tw = d["t"][idx[0]:idx[-1] + 1]
        au.plot(tw, self.u[idx[0]:idx[-1] + 1], color=TEXT_COLOR, lw=1.0)
        if self.contact is not None:
            stuck = self.contact[idx[0]:idx[-1] + 1] == 0
            if np.any(stuck):
                au.fill_between(tw, 0, 1, where=stuck, transform=au.get_xaxis_transform(),
                                color=STUCK_COLOR, alpha=0.35, lw=0, label="stuck")
                au.legend(loc="upper right", fontsize=7, frameon=False)
        au.axhline(0.0, color="0.6", lw=0.5)
        self.cursor = au.axvline(tw[0], color=BOB_COLOR, lw=1.2)
        (self.u_dot,) = au.plot([], [], "o", color=BOB_COLOR, ms=4)
        au.set_xlim(tw[0], tw[-1] if tw[-1] > tw[0] else tw[0] + 1.0)
        au.set_xlabel("t  [√(l/g)]", fontsize=8)
        au.set_ylabel("torque u", fontsize=8)
        au.tick_params(labelsize=7)
        au.grid(alpha=0.3)

    def update(self, i: int) -> None:
        d, r = self.d, self.r
        cx, cy = self.cx[i], self.cy[i]
        a, b = d["alpha"][i], d["beta"][i]
        x0, x1 = cx - self.half_w, cx + self.half_w
        y0, y1 = cy - self.below, cy + self.above
        self.ax.set_xlim(x0, x1)
        self.ax.set_ylim(y0, y1)
        k0 = max(int(np.searchsorted(self.sx, x0)) - 1, 0)
        k1 = min(int(np.searchsorted(self.sx, x1)) + 1, self.sx.size)
        sx, sy = self.sx[k0:k1], self.sy[k0:k1]
        self.surface.set_data(sx, sy)
        m0, m1 = np.searchsorted(self.rx, x0), np.searchsorted(self.rx, x1)
        self.ruler.set_data(self.rx[m0:m1], self.ry[m0:m1])
        bottom = min(float(sy.min()), y0) - 1.0
        self.ground.set_xy(np.column_stack((np.r_[sx[0], sx, sx[-1]],
                                            np.r_[bottom, sy, bottom])))
        self.wheel.center = (cx, cy)
        self.spoke.set_data([cx, cx + r * math.sin(b)], [cy, cy + r * math.cos(b)])
        tip = (cx + self.length * math.sin(a), cy + self.length * math.cos(a))
        self.rod.set_data([cx, tip[0]], [cy, tip[1]])
        self.bob.center = tip
        t = d["t"][i]
        self.t_text.set_text(f"t = {t:.{self.decimals}f}  ({t * self.T:.{self.decimals}f} s)")
        self.u_text.set_text(f"u = {self.u[i]:+.4g}")
        c = None if self.contact is None else int(round(self.contact[i]))
        stuck = c == 0
        self.state_text.set_text("contact: " + ("unknown" if c is None
                                                else CONTACT_TEXT.get(c, str(c))))
        self.state_text.set_color(STUCK_TEXT if stuck else TEXT_COLOR)
        self.state_text.set_fontweight("bold" if stuck else "normal")
        self.wheel.set_facecolor(STUCK_COLOR if stuck else ROLL_COLOR)
        self.angle_text.set_text(f"x = {cx:+.3f} m\nα = {a:+.4f} rad\nβ = {b:+.3f} rad\n"
                                 f"β' = {d['beta_dot'][i]:+.4f}")
        self.cursor.set_xdata([t, t])
        self.u_dot.set_data([t], [self.u[i]])


def render(scene: Scene, idx, gif: str, fps: float, mp4: str | None = None) -> int:
    """Draw the frames into gif (and mp4); the number of frames written."""
    from PIL import Image

    frames = []
    writer = None
    if mp4:
        from matplotlib.animation import FFMpegWriter
        writer = FFMpegWriter(fps=fps, codec="libx264",
                              extra_args=["-pix_fmt", "yuv420p",
                                          "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])
        writer.setup(scene.fig, mp4, dpi=scene.fig.dpi)
    try:
        for i in idx:
            scene.update(int(i))
            scene.canvas.draw()
            rgb = np.asarray(scene.canvas.buffer_rgba())[..., :3]
            frames.append(Image.fromarray(rgb).convert("P", palette=Image.Palette.ADAPTIVE))
            if writer is not None:
                writer.grab_frame()
    finally:
        if writer is not None:
            writer.finish()
    folder = os.path.dirname(os.path.abspath(gif))
    os.makedirs(folder, exist_ok=True)
    frames[0].save(gif, save_all=True, append_images=frames[1:], loop=0,
                   duration=max(int(round(1000.0 / fps)), 10))
    return len(frames)


def main(argv=None) -> int:
    from wip_core.harness.cli import common_args, load_config, output_folder

    ap = argparse.ArgumentParser(prog="wip-animate", description=__doc__, epilog=EXIT_CODES,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("input", help="wip-simulate CSV, or a bag folder")
    common_args(ap)
    ap.add_argument("--out", default=None, help="the GIF (default: <stem>.gif beside the input)")
    ap.add_argument("--mp4", action="store_true",
                    help="also an MP4 (the GIF's name with .mp4), when ffmpeg is on PATH")
    ap.add_argument("--fps", type=float, default=20.0, help="frames per second (default 20)")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--every", type=int, default=None, metavar="N",
                   help="draw every N-th sample (default: at most 200 frames)")
    g.add_argument("--frames", type=int, default=None, metavar="N",
                   help="N frames, evenly spaced over the window")
    ap.add_argument("--stops", action="store_true",
                    help="also draw the first sample of each stop (contact 0) that the stride "
                         "skips, so that every time the wheel sticks shows")
    ap.add_argument("--start", type=float, default=None, help="first time [model units]")
    ap.add_argument("--end", type=float, default=None, help="last time [model units]")
    ap.add_argument("--dpi", type=float, default=80.0, help="resolution (default 80: 560x416)")
    args = ap.parse_args(argv)
    errors: tuple = (OSError, ValueError, KeyError, params.ParameterError,
                     subprocess.CalledProcessError)
    try:
        from rosbags.rosbag2 import ReaderError
        errors = (*errors, ReaderError)
    except ImportError:
        pass
    try:
        for name in ("every", "frames"):
            v = getattr(args, name)
            if v is not None and v < 1:
                raise ValueError(f"--{name} must be >= 1")
        if not (args.fps > 0 and args.dpi > 0):
            raise ValueError("--fps and --dpi must be > 0")
        cfg = load_config(args)
        d = load(args.input, cfg)
        if args.stops and "contact" not in d:
            raise ValueError(f"--stops: {args.input} has no contact column")
        idx = frame_indices(d["t"], args.start, args.end, args.every, args.frames,
                            d["contact"] if args.stops else None)
        src = args.input.rstrip("/")
        gif = args.out or os.path.splitext(src)[0] + ".gif"
        output_folder(gif, "wip-animate", "--out")
        mp4 = None
        if args.mp4:
            if shutil.which("ffmpeg"):
                mp4 = os.path.splitext(gif)[0] + ".mp4"
            else:
                print("wip-animate: --mp4: no ffmpeg on PATH, writing the GIF only",
                      file=sys.stderr)
        n = render(Scene(d, idx, cfg, args.dpi), idx, gif, args.fps, mp4)
    except errors as e:
        print(f"wip-animate: {' '.join(str(e).split())}", file=sys.stderr)
        return 2
    t0, t1 = d["t"][idx[0]], d["t"][idx[-1]]
    stride = ("evenly spaced" if args.frames else
              f"every {idx[1] - idx[0]} samples" if idx.size > 1 else "one sample")
    if args.stops:
        stride += ", and each stop"
    what = (f"{n} frames ({stride}) at {args.fps:g} fps, t = {t0:g}..{t1:g}: the wheel and "
            "pendulum on z(beta), the torque u and the contact state")
    for f in (gif, mp4):
        if f:
            print(f"wip-animate: wrote {f}: {what}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
