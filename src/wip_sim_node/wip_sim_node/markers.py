"""The robot's plain geometry for visualisation (the plant's wip/markers); no ROS import.

World frame, REP 103: x forward, y left, z up. The model is planar in the x-z plane with the
wheel axle along y; alpha > 0 leans the pendulum towards +x and beta > 0 rolls the wheel
towards +x (both are positive rotations about +y). Lengths in metres: r = wheel_radius,
l = r / rho.

The wheel centre moves along the surface as wip_core.sensing.sensors has it, dC/dbeta = r (cos z,
sin z) with z = z(beta) the surface inclination, from C(0) = r (-sin z(0), cos z(0)) (the
contact point at beta = 0 is the origin): on level ground C = (r beta, r). The surface drawn
under the wheel is the contact point's path S(b) = C(b) + r (sin z(b), -cos z(b)) for b
around the wheel's beta. The bob is at C + l (sin alpha, cos alpha); the spoke ends at the
rim point that was on top at beta = 0, C + r (sin beta, cos beta).

MarkerSchedule says which control periods get a MarkerArray: the first period at or after
each k / ros.markers_hz seconds of plant time, so a run of D seconds has floor(D hz) + 1 of
them (at most one per period) whatever the wall clock does.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wip_core import params

SURFACE_HALF_SPAN = 1.5     # the surface drawn this far [units of l] either side of the wheel
SURFACE_POINTS = 61
WHEEL_WIDTH = 0.4           # [units of r]
_GL_X, _GL_W = np.polynomial.legendre.leggauss(6)


@dataclass(frozen=True)
class RobotGeometry:
    """One pose of the robot, in metres in the world frame (x, z): the plane y = 0."""

    t: float                    # model time
    t_s: float                  # plant time [s]
    centre: tuple               # wheel centre (x, z)
    radius: float               # r
    width: float                # wheel width along y
    rod_length: float           # l, axle to bob
    tip: tuple                  # the bob (x, z)
    spoke: tuple                # the rim point marking beta (x, z)
    surface: tuple              # ((x, z), ...): the contact path around the wheel, in order
    alpha: float
    beta: float
    beta_dot: float
    u: float
    contact: int


class Surface:
    """z(b), the surface inclination under wheel angle b, and the wheel centre's path C(b).

    Mirrors wip_core.dynamics.kernel.surface_z (constant, sinusoid, piecewise constant; parameters
    surface.*). C is exact for the constant and piecewise profiles; for the sinusoid it is
    integrated (6-point Gauss-Legendre on pieces of at most 0.05 rad and 1/20 of a
    wavelength) from the last point asked for, so a run's centres are those of its own
    sequence of angles.
    """

    def __init__(self, cfg: params.Config, radius: float):
        cfg = params.config(cfg)
        self.r = radius
        self.kind = cfg.surface.kind
        self.z0 = cfg.surface.z0
        self.a, self.k, self.phase = (cfg.surface.amplitude, cfg.surface.wavenumber,
                                      cfg.surface.phase)
        self.breaks = np.asarray(cfg.surface.breaks, dtype=float)
        self.values = np.asarray(cfg.surface.values, dtype=float)
        self.step = min(0.05, 2.0 * math.pi / max(abs(self.k), 1e-12) / 20.0)
        z = float(self.z(0.0))
        self._origin = np.array([-radius * math.sin(z), radius * math.cos(z)])
        self._last = (0.0, self._origin)

    def z(self, b):
        """Return the inclination [rad] at wheel angle(s) b (a float or an array of them)."""
        b = np.asarray(b, dtype=float)
        if self.kind == "constant":
            out = np.full(b.shape, self.z0)
        elif self.kind == "sinusoid":
            out = self.z0 + self.a * np.sin(self.k * b + self.phase)
        else:
            out = self.values[np.searchsorted(self.breaks, b, side="right")]
        return float(out) if out.ndim == 0 else out

    def integrals(self, edges) -> np.ndarray:
        """Return the integrals of (cos z, sin z) over [edges[i], edges[i+1]], shape (n-1, 2)."""
        e = np.asarray(edges, dtype=float)
        if self.kind == "constant":
            return np.diff(e)[:, None] * np.array([math.cos(self.z0), math.sin(self.z0)])
        if self.kind == "piecewise":
            out = np.zeros((e.size - 1, 2))
            for i, (b0, b1) in enumerate(zip(e[:-1], e[1:])):
                lo, hi = min(b0, b1), max(b0, b1)
                cuts = np.concatenate(([lo], self.breaks[(self.breaks > lo)
                                                         & (self.breaks < hi)], [hi]))
                z = self.z(0.5 * (cuts[:-1] + cuts[1:]))
                d = np.diff(cuts) * (1.0 if b1 >= b0 else -1.0)
                out[i] = (d @ np.cos(z), d @ np.sin(z))
            return out
        d = np.diff(e)
        m = max(1, math.ceil(float(np.abs(d).max(initial=0.0)) / self.step))
        h = d / m                                                   # (n-1,)
        x = (e[:-1, None, None] + h[:, None, None]
             * (np.arange(m)[None, :, None] + 0.5 + 0.5 * _GL_X[None, None, :]))
        z = self.z(x)
        w = 0.5 * h[:, None, None] * _GL_W[None, None, :]
        return np.stack([(w * np.cos(z)).sum(axis=(1, 2)), (w * np.sin(z)).sum(axis=(1, 2))],
                        axis=1)

    def centre(self, b: float) -> tuple:
        """Return where the wheel centre is at wheel angle b: (x, z) [m]."""
        b0, c0 = self._last if self.kind == "sinusoid" else (0.0, self._origin)
        if self.kind == "constant":
            # Closed form from the origin: on level ground exactly (r b, r).
            c = (float(self._origin[0]) + self.r * b * math.cos(self.z0),
                 float(self._origin[1]) + self.r * b * math.sin(self.z0))
        else:
            x, z = c0 + self.r * self.integrals([b0, b])[0]
            c = (float(x), float(z))
        if self.kind == "sinusoid":
            self._last = (b, np.array(c))
        return c

    def profile(self, b: float, c: tuple, half_span: float, n: int) -> tuple:
        """Return n contact points for wheel angles b - half_span .. b + half_span, in order.

        c is the centre at b; the path is integrated outwards from it.
        """
        mid = (n - 1) // 2
        bs = b + (2.0 * half_span / (n - 1)) * (np.arange(n) - mid)
        bs[mid] = b
        cum = np.vstack([np.zeros(2), np.cumsum(self.integrals(bs), axis=0)])
        centres = np.asarray(c, dtype=float) + self.r * (cum - cum[mid])
        z = np.asarray(self.z(bs), dtype=float)
        xs = centres[:, 0] + self.r * np.sin(z)
        zs = centres[:, 1] - self.r * np.cos(z)
        return tuple(zip(xs.tolist(), zs.tolist()))


class RobotShape:
    """The robot of parameters cfg: geometry(s, t_s) for a wip_core.dynamics.model.TrueSample."""

    def __init__(self, cfg: params.Config):
        cfg = params.config(cfg)
        self.r = cfg.wheel_radius
        self.rod = self.r / cfg.rho                             # l
        self.surface = Surface(cfg, self.r)
        self.half_span = SURFACE_HALF_SPAN * self.rod / self.r   # in wheel angle

    def geometry(self, s, t_s: float) -> RobotGeometry:
        c = self.surface.centre(s.beta)
        tip = (c[0] + self.rod * math.sin(s.alpha), c[1] + self.rod * math.cos(s.alpha))
        spoke = (c[0] + self.r * math.sin(s.beta), c[1] + self.r * math.cos(s.beta))
        prof = self.surface.profile(s.beta, c, self.half_span, SURFACE_POINTS)
        return RobotGeometry(t=s.t, t_s=t_s, centre=c, radius=self.r,
                             width=WHEEL_WIDTH * self.r, rod_length=self.rod, tip=tip,
                             spoke=spoke, surface=prof, alpha=s.alpha, beta=s.beta,
                             beta_dot=s.beta_dot, u=s.u, contact=int(s.contact))


class MarkerSchedule:
    """Which periods get markers: the first at or after each k / hz s of plant time."""

    def __init__(self, hz: float):
        self.hz = hz
        self._next = 0          # k of the next instant k / hz due

    def due(self, t_s: float) -> bool:
        if self.hz <= 0.0 or t_s * self.hz < self._next - 1e-9:
            return False
        self._next = math.floor(t_s * self.hz + 1e-9) + 1
        return True
