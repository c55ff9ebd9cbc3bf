"""The laser: Gaussian spot with Beer-Lambert attenuation (METHOD 3.2) on a scan path.

    Q(x, y, z) = A * beta * 2P/(pi r^2) * exp(-2 rho^2 / r^2) * exp(-beta z)   [W/m^3]

The source is separable in x, y and z and the mesh is a tensor product, so the
consistent nodal load of trilinear elements is a product of three 1D integrals
of hat functions.  Along the direction of motion the load is also integrated
exactly in time: over a step the spot centre moves from s_a to s_b and

    int Q dt = (1/v) int_{s_a}^{s_b} g(x - s) ds = (1/v) [Gc(x - s_a) - Gc(x - s_b)]

with Gc the cumulative Gaussian (an erf), so the energy delivered in a step is
exact whatever the step size; the 1D integrals use 4-point Gauss-Legendre per
element (the integrands vary over r = 0.3 mm and 1/beta ~ 0.1 mm, the elements
are 0.01-0.05 mm, so the quadrature error is far below 1e-6).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.special import erf

from ...errors import InputError, require_positive

_GL_X, _GL_W = np.polynomial.legendre.leggauss(4)
_GL_X = 0.5 * (_GL_X + 1.0)  # on [0, 1]
_GL_W = 0.5 * _GL_W


@dataclass(frozen=True)
class Beam:
    spot_radius_m: float = 0.3e-3
    attenuation_per_m: float = 8000.0
    absorptivity: float = 1.0

    def __post_init__(self):
        require_positive("spot radius (m)", self.spot_radius_m)
        require_positive("attenuation beta (1/m)", self.attenuation_per_m)
        require_positive("absorptivity A", self.absorptivity)


@dataclass(frozen=True)
class Segment:
    """A straight, axis-aligned laser pass from (x0, y0) to (x1, y1) at power P, speed v."""

    x0: float
    y0: float
    x1: float
    y1: float
    power_W: float
    speed_m_s: float
    delay_s: float = 0.0   # idle time (jump) before the pass starts

    def __post_init__(self):
        require_positive("laser power (W)", self.power_W)
        require_positive("scan speed (m/s)", self.speed_m_s)
        if self.delay_s < 0:
            raise InputError("segment delay (s)", self.delay_s, "must be >= 0")
        if (self.x0 != self.x1) == (self.y0 != self.y1):
            raise InputError("scan segment", (self.x0, self.y0, self.x1, self.y1),
                             "must run along x or along y and have non-zero length")

    @property
    def along_x(self) -> bool:
        return self.x0 != self.x1

    @property
    def length_m(self) -> float:
        return abs(self.x1 - self.x0) + abs(self.y1 - self.y0)

    @property
    def duration_s(self) -> float:
        return self.length_m / self.speed_m_s


@dataclass(frozen=True)
class ScanPath:
    segments: tuple[Segment, ...]
    start_times_s: tuple[float, ...] = field(init=False)

    def __post_init__(self):
        if not self.segments:
            raise InputError("scan path", "[]", "needs at least one segment")
        t, starts = 0.0, []
        for s in self.segments:
            t += s.delay_s
            starts.append(t)
            t += s.duration_s
        object.__setattr__(self, "start_times_s", tuple(starts))

    @property
    def end_time_s(self) -> float:
        return self.start_times_s[-1] + self.segments[-1].duration_s

    @property
    def bbox(self) -> tuple[float, float, float, float]:
        xs = [v for s in self.segments for v in (s.x0, s.x1)]
        ys = [v for s in self.segments for v in (s.y0, s.y1)]
        return (min(xs), max(xs), min(ys), max(ys))

    def position(self, t: float) -> tuple[float, float] | None:
        """Spot centre at time t, or None while the laser is off."""
        for s, t0 in zip(self.segments, self.start_times_s):
            if t0 <= t <= t0 + s.duration_s:
                f = (t - t0) / s.duration_s
                return (s.x0 + f * (s.x1 - s.x0), s.y0 + f * (s.y1 - s.y0))
        return None


def single_track(power_W: float, speed_m_s: float, length_m: float = 2.4e-3) -> ScanPath:
    """One pass along +x from x = 0 at y = 0."""
    return ScanPath((Segment(0.0, 0.0, require_positive("track length (m)", length_m), 0.0,
                             power_W, speed_m_s),))


def hatched_tracks(power_W: float, speed_m_s: float, hatch_m: float, n_tracks: int = 3,
                   length_m: float = 2.4e-3, serpentine: bool = True, jump_s: float = 0.0) -> ScanPath:
    """n parallel passes along x at spacing h (centred on y = 0), back and forth if serpentine."""
    h = require_positive("hatch spacing (m)", hatch_m)
    if int(n_tracks) < 1:
        raise InputError("number of tracks", n_tracks, "must be >= 1")
    segs = []
    for i in range(int(n_tracks)):
        y = (i - (n_tracks - 1) / 2.0) * h
        fwd = (i % 2 == 0) or not serpentine
        x0, x1 = (0.0, length_m) if fwd else (length_m, 0.0)
        segs.append(Segment(x0, y, x1, y, power_W, speed_m_s, delay_s=jump_s if i else 0.0))
    return ScanPath(tuple(segs))


def contour_pass(power_W: float, speed_m_s: float, part_x_m: tuple[float, float],
                 part_y_m: tuple[float, float], beam_offset_m: float) -> ScanPath:
    """The contour of a rectangular part, the beam moved inward by the beam offset."""
    o = float(beam_offset_m)
    xa, xb = part_x_m[0] + o, part_x_m[1] - o
    ya, yb = part_y_m[0] + o, part_y_m[1] - o
    if not (xa < xb and ya < yb):
        raise InputError("beam offset (m)", o, "must be less than half the part's width and length")
    pts = [(xa, ya), (xb, ya), (xb, yb), (xa, yb), (xa, ya)]
    return ScanPath(tuple(Segment(p[0], p[1], q[0], q[1], power_W, speed_m_s)
                          for p, q in zip(pts[:-1], pts[1:])))


# --------------------------------------------------------------------------- nodal loads

def _hat_integral(nodes: np.ndarray, f) -> np.ndarray:
    """int phi_i(x) f(x) dx for every 1D hat function phi_i on `nodes`."""
    h = np.diff(nodes)
    xq = nodes[:-1, None] + h[:, None] * _GL_X[None, :]
    fq = f(xq) * (_GL_W[None, :] * h[:, None])
    out = np.zeros(len(nodes))
    out[:-1] += (fq * (1.0 - _GL_X)[None, :]).sum(axis=1)
    out[1:] += (fq * _GL_X[None, :]).sum(axis=1)
    return out


def depth_profile(z: np.ndarray, beam: Beam) -> np.ndarray:
    """int phi_k(z) beta exp(-beta z) dz: the fraction of the energy each node layer takes."""
    b = beam.attenuation_per_m
    return _hat_integral(z, lambda zz: b * np.exp(-b * zz))


def _gauss(r):
    return lambda u: np.exp(-2.0 * u * u / (r * r))


def _cum_gauss(r):
    c = r * np.sqrt(np.pi / 8.0)
    return lambda u: c * (1.0 + erf(np.sqrt(2.0) * u / r))


def step_loads(path: ScanPath, beam: Beam, x: np.ndarray, y: np.ndarray, t0: float, t1: float):
    """Energy factors of the step [t0, t1]: list of (Ex, Ey) 1D arrays per active segment.

    The energy (J) delivered to node (i, j, k) is sum over the list of
    Ex[i] * Ey[j] * Ez[k] with Ez = depth_profile(z, beam); Ex carries the
    constant A * 2P / (pi r^2) / v.  Also returns the nominal energy A * P * dt_on.
    """
    r = beam.spot_radius_m
    g, G = _gauss(r), _cum_gauss(r)
    out, nominal = [], 0.0
    for s, ts in zip(path.segments, path.start_times_s):
        te = ts + s.duration_s
        a, b = max(t0, ts), min(t1, te)
        if b <= a:
            continue
        c = beam.absorptivity * 2.0 * s.power_W / (np.pi * r * r) / s.speed_m_s
        fa, fb = (a - ts) / s.duration_s, (b - ts) / s.duration_s
        if s.along_x:
            pa, pb = s.x0 + fa * (s.x1 - s.x0), s.x0 + fb * (s.x1 - s.x0)
            mov, across, y_or_x = x, y, s.y0
        else:
            pa, pb = s.y0 + fa * (s.y1 - s.y0), s.y0 + fb * (s.y1 - s.y0)
            mov, across, y_or_x = y, x, s.x0
        sign = 1.0 if pb >= pa else -1.0
        e_mov = c * sign * _hat_integral(mov, lambda u: G(u - pa) - G(u - pb))
        e_across = _hat_integral(across, lambda u: g(u - y_or_x))
        out.append((e_mov, e_across) if s.along_x else (e_across, e_mov))
        nominal += beam.absorptivity * s.power_W * (b - a)
    return out, nominal
