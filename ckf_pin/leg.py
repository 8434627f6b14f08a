"""Leg geometry of one sample: tau(theta), knee angle from a distance, constraint functions (spec 4.1, 5).

One implementation, used by the filter core (:mod:`ckf_pin.ckf`) and by
everything else: the functions below are numba-compiled and take one leg's
geometry of one sample packed as ``g = [h, v0, s, a]`` (a 4 x 3 array of world
vectors that Pinocchio's forward kinematics produced for the sample's pelvis
and shank orientations, see :meth:`ckf_pin.model.SubjectModel.leg_geometry`):

* ``h``  mid-pelvis to hip joint centre, m,
* ``v0`` hip to knee with the knee straight (thigh aligned with the shank), m,
* ``s``  knee to ankle, m,
* ``a``  knee axis (unit; positive rotation = flexion).

With the knee flexed by theta the thigh is the straight thigh rotated by
``-theta`` about ``a`` (the shank orientation is held), so

    tau(theta) = h + Rot(a, -theta) v0 + s.

For the URDF's knee axis = shank y this is exactly spec 4.1's
``psi - d_lt (cos theta z_LS - sin theta x_LS)``; the tests check it.
:class:`LegGeometry` holds the same vectors for many samples and applies the
compiled functions sample by sample (the tests' oracles and post-processing use
it). Running with ``NUMBA_DISABLE_JIT=1`` executes the very same source as
Python.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .kernels import kernel

ROOT_TOLERANCE_RAD = float(np.deg2rad(5.0))
"""Tolerance outside the knee range within which a root of spec 4.1 still counts as inside."""
H, V0, S, A = 0, 1, 2, 3
"""Rows of a packed leg geometry ``g``."""


# --------------------------------------------------------------------------- 3-vector helpers
@kernel(inline=True)
def dot3(a: np.ndarray, b: np.ndarray) -> float:
    """Dot product of two 3-vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@kernel
def cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product of two 3-vectors."""
    out = np.empty(3)
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


@kernel
def rotate3(axis: np.ndarray, angle: float, v: np.ndarray) -> np.ndarray:
    """Rodrigues rotation of v about the unit axis by angle (rad)."""
    c, s = math.cos(angle), math.sin(angle)
    return v * c + cross3(axis, v) * s + axis * (dot3(axis, v) * (1.0 - c))


@kernel
def wrap_angle(angle: float) -> float:
    """Angle wrapped into (-pi, pi], rad."""
    return math.atan2(math.sin(angle), math.cos(angle))


# --------------------------------------------------------------------------- tau(theta)
@kernel
def pelvis_to_ankle_into(g: np.ndarray, knee_flexion_rad: float, out: np.ndarray) -> None:
    """tau(theta) (world, m) written into out: h + Rot(a, -theta) v0 + s, without temporaries."""
    c, s = math.cos(-knee_flexion_rad), math.sin(-knee_flexion_rad)
    adv = g[A, 0] * g[V0, 0] + g[A, 1] * g[V0, 1] + g[A, 2] * g[V0, 2]
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        axv = g[A, j] * g[V0, k] - g[A, k] * g[V0, j]
        out[i] = g[H, i] + (g[V0, i] * c + axv * s + g[A, i] * (adv * (1.0 - c))) + g[S, i]


@kernel(inline=True)
def pelvis_to_ankle(g: np.ndarray, knee_flexion_rad: float) -> np.ndarray:
    """tau(theta): mid-pelvis to ankle joint centre, world, m."""
    out = np.empty(3)
    pelvis_to_ankle_into(g, knee_flexion_rad, out)
    return out


@kernel(inline=True)
def pelvis_to_ankle_derivative(g: np.ndarray, knee_flexion_rad: float) -> np.ndarray:
    """d tau / d theta, m/rad."""
    return -cross3(g[A], rotate3(g[A], -knee_flexion_rad, g[V0]))


@kernel
def _harmonic_dots(g: np.ndarray) -> tuple[float, float, float, float]:
    """c.c, w_c.w_c, c.w_c and c.w_s of ``tau(theta) = c + cos(theta) w_c + sin(theta) w_s``.

    ``v_par = a (a . v0)``, ``w_c = v0 - v_par``, ``w_s = -(a x v0)``, ``c = h + s + v_par`` (m).
    """
    adv = g[A, 0] * g[V0, 0] + g[A, 1] * g[V0, 1] + g[A, 2] * g[V0, 2]
    cc = wcwc = cwc = cws = 0.0
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        v_par = g[A, i] * adv
        wc = g[V0, i] - v_par
        ws = -(g[A, j] * g[V0, k] - g[A, k] * g[V0, j])
        c = g[H, i] + g[S, i] + v_par
        cc += c * c
        wcwc += wc * wc
        cwc += c * wc
        cws += c * ws
    return cc, wcwc, cwc, cws


@kernel
def max_reach(g: np.ndarray) -> float:
    """Largest pelvis-ankle distance the leg can reach (any knee angle), m."""
    cc, wcwc, _, _ = _harmonic_dots(g)
    return math.sqrt(cc + wcwc + 2.0 * math.sqrt(cc) * math.sqrt(wcwc))


@kernel
def _distance_terms(g: np.ndarray, distance_m: float) -> tuple[float, float, float]:
    cc, wcwc, cwc, cws = _harmonic_dots(g)
    return 2.0 * cwc, 2.0 * cws, distance_m * distance_m - cc - wcwc


@kernel
def knee_roots(g: np.ndarray, distance_m: float) -> tuple[float, float, bool]:
    """Both knee angles that give a pelvis-ankle distance (spec 4.1), over the full circle.

    Solves ``alpha cos(theta) + beta sin(theta) = gamma`` with atan2 (no fold).

    Returns
    -------
    root_plus, root_minus : float
        Angles in (-pi, pi], rad.
    clamped : bool
        The distance was out of reach (negative discriminant clamped to zero,
        both roots equal: the closest reachable pose).
    """
    alpha, beta, gamma = _distance_terms(g, distance_m)
    rho = math.hypot(alpha, beta)
    phi = math.atan2(beta, alpha)
    ratio = gamma / rho if rho > 1e-12 else 0.0
    half = math.acos(min(max(ratio, -1.0), 1.0))
    return wrap_angle(phi + half), wrap_angle(phi - half), abs(ratio) > 1.0


@kernel
def knee_roots_paper(g: np.ndarray, distance_m: float) -> tuple[float, float, bool]:
    """The paper's solution: theta = acos(|cos theta|), folded into [0, 90] deg; (root+, root-, clamped)."""
    alpha, beta, gamma = _distance_terms(g, distance_m)
    rho2 = alpha * alpha + beta * beta
    disc = rho2 - gamma * gamma
    root = math.sqrt(max(disc, 0.0))
    cos_p = (alpha * gamma + beta * root) / rho2
    cos_m = (alpha * gamma - beta * root) / rho2
    return (math.acos(min(max(abs(cos_p), 0.0), 1.0)), math.acos(min(max(abs(cos_m), 0.0), 1.0)), disc < 0.0)


@kernel
def knee_from_distance(g: np.ndarray, distance_m: float, predicted_knee_rad: float, lower_rad: float,
                       upper_rad: float, paper_fold: bool, root_tolerance_rad: float) -> float:
    """The knee-angle pseudo-measurement of spec 4.1, rad.

    Keeps the roots inside ``[lower, upper]`` (with ``root_tolerance_rad``); of
    two inside, the one closer to the prediction; clamps only when neither is
    inside (the root closest to the range). ``paper_fold`` reproduces the
    paper: fold into [0, 90] deg and take the root closer to the prediction.
    """
    if paper_fold:
        r1, r2, _ = knee_roots_paper(g, distance_m)
        return r1 if abs(r1 - predicted_knee_rad) <= abs(r2 - predicted_knee_rad) else r2
    r1, r2, _ = knee_roots(g, distance_m)
    lo, hi, tol = lower_rad, upper_rad, root_tolerance_rad
    in1 = lo - tol <= r1 <= hi + tol
    in2 = lo - tol <= r2 <= hi + tol
    if in1 and in2:
        best = r1 if abs(r1 - predicted_knee_rad) <= abs(r2 - predicted_knee_rad) else r2
    elif in1:
        best = r1
    elif in2:
        best = r2
    else:
        best = r1 if max(lo - r1, r1 - hi) <= max(lo - r2, r2 - hi) else r2
    return min(max(best, lo), hi)


# --------------------------------------------------------------------------- constraints (spec 5)
@kernel(inline=True)
def thigh_vector(g: np.ndarray, mid_pelvis: np.ndarray, ankle: np.ndarray) -> np.ndarray:
    """f(x): knee-to-hip vector implied by the state positions, world, m."""
    out = np.empty(3)
    for i in range(3):
        out[i] = mid_pelvis[i] + g[H, i] - (ankle[i] - g[S, i])
    return out


@kernel(inline=True)
def _angle_terms(g: np.ndarray, mid_pelvis: np.ndarray, ankle: np.ndarray) -> tuple[float, float]:
    """(a x v0) . u and v0_perp . u for u = -f (the knee-to-hip vector reversed), without temporaries."""
    adv = g[A, 0] * g[V0, 0] + g[A, 1] * g[V0, 1] + g[A, 2] * g[V0, 2]
    y = x = 0.0
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        u = -(mid_pelvis[i] + g[H, i] - (ankle[i] - g[S, i]))
        y += (g[A, j] * g[V0, k] - g[A, k] * g[V0, j]) * u
        x += (g[V0, i] - g[A, i] * adv) * u
    return y, x


@kernel(inline=True)
def knee_angle(g: np.ndarray, mid_pelvis: np.ndarray, ankle: np.ndarray) -> float:
    """Knee flexion implied by the state positions, rad."""
    y, x = _angle_terms(g, mid_pelvis, ankle)
    return -math.atan2(y, x)


@kernel(inline=True)
def knee_angle_gradient_into(g: np.ndarray, mid_pelvis: np.ndarray, ankle: np.ndarray, out: np.ndarray) -> None:
    """d theta / d p_MP (rad/m) written into out (d theta / d p_A is its negative)."""
    y, x = _angle_terms(g, mid_pelvis, ankle)
    adv = g[A, 0] * g[V0, 0] + g[A, 1] * g[V0, 1] + g[A, 2] * g[V0, 2]
    inv = 1.0 / (x * x + y * y)
    # theta = -phi(u), u = -(p_MP - p_A + const) -> d theta / d p_MP = d phi / d u
    for i in range(3):
        j, k = (i + 1) % 3, (i + 2) % 3
        out[i] = (x * (g[A, j] * g[V0, k] - g[A, k] * g[V0, j]) - y * (g[V0, i] - g[A, i] * adv)) * inv


@kernel
def knee_angle_gradient(g: np.ndarray, mid_pelvis: np.ndarray, ankle: np.ndarray) -> np.ndarray:
    """d theta / d p_MP, rad/m (d theta / d p_A is its negative)."""
    out = np.empty(3)
    knee_angle_gradient_into(g, mid_pelvis, ankle, out)
    return out


@kernel(inline=True)
def hinge_residual(g: np.ndarray, mid_pelvis: np.ndarray, ankle: np.ndarray) -> float:
    """a . f + a . v0, m: zero when the thigh is perpendicular to the knee axis like the model's."""
    v = 0.0
    for i in range(3):
        v += g[A, i] * (mid_pelvis[i] + g[H, i] - (ankle[i] - g[S, i])) + g[A, i] * g[V0, i]
    return v


# --------------------------------------------------------------------------- many samples
@kernel
def _tau_many(geo: np.ndarray, theta: np.ndarray, derivative: bool) -> np.ndarray:
    out = np.empty((len(geo), 3))
    for k in range(len(geo)):
        out[k] = pelvis_to_ankle_derivative(geo[k], theta[k]) if derivative else pelvis_to_ankle(geo[k], theta[k])
    return out


@kernel
def _roots_many(geo: np.ndarray, d: np.ndarray, paper: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = len(geo)
    r1, r2, clamped = np.empty(n), np.empty(n), np.empty(n, np.bool_)
    for k in range(n):
        r1[k], r2[k], clamped[k] = knee_roots_paper(geo[k], d[k]) if paper else knee_roots(geo[k], d[k])
    return r1, r2, clamped


@kernel
def _positions_many(geo: np.ndarray, mp: np.ndarray, pa: np.ndarray, what: int) -> np.ndarray:
    n = len(geo)
    out = np.empty((n, 3)) if what in (0, 3) else np.empty((n, 1))
    for k in range(n):
        if what == 0:
            out[k] = thigh_vector(geo[k], mp[k], pa[k])
        elif what == 1:
            out[k, 0] = knee_angle(geo[k], mp[k], pa[k])
        elif what == 2:
            out[k, 0] = hinge_residual(geo[k], mp[k], pa[k])
        else:
            out[k] = knee_angle_gradient(geo[k], mp[k], pa[k])
    return out


@dataclass(frozen=True)
class LegGeometry:
    """World-frame leg geometry of one leg, for one sample (arrays (3,)) or many ((N, 3)).

    Attributes
    ----------
    hip_from_mid_pelvis : ndarray
        ``h``, m.
    knee_from_hip_straight : ndarray
        ``v0``, m (length = thigh length).
    ankle_from_knee : ndarray
        ``s``, m (length = shank length).
    knee_axis : ndarray
        ``a``, unit.
    shank_rotation : ndarray, shape (..., 3, 3)
        Shank-to-world rotation the geometry was built for.
    knee_limits_rad : tuple of float
        Knee range of motion of the model (URDF joint limits), rad.
    """

    hip_from_mid_pelvis: np.ndarray
    knee_from_hip_straight: np.ndarray
    ankle_from_knee: np.ndarray
    knee_axis: np.ndarray
    shank_rotation: np.ndarray
    knee_limits_rad: tuple[float, float]

    def sample(self, k: int) -> LegGeometry:
        """The geometry of sample k alone."""
        return LegGeometry(self.hip_from_mid_pelvis[k], self.knee_from_hip_straight[k],
                           self.ankle_from_knee[k], self.knee_axis[k], self.shank_rotation[k],
                           self.knee_limits_rad)

    def packed(self) -> np.ndarray:
        """``[h, v0, s, a]`` per sample, shape (N, 4, 3) (N = 1 for a single sample)."""
        vectors = (self.hip_from_mid_pelvis, self.knee_from_hip_straight, self.ankle_from_knee, self.knee_axis)
        return np.ascontiguousarray(np.stack([np.atleast_2d(v) for v in vectors], axis=1), dtype=float)

    @property
    def _single(self) -> bool:
        return np.ndim(self.hip_from_mid_pelvis) == 1

    def _out(self, values: np.ndarray, scalar: bool = False) -> np.ndarray:
        values = values[:, 0] if scalar else values
        return values[0] if self._single else values

    def _points(self, p: np.ndarray, n: int) -> np.ndarray:
        return np.ascontiguousarray(np.broadcast_to(np.asarray(p, dtype=float), (n, 3)))

    # ---------------------------------------------------------------- tau(theta)
    def pelvis_to_ankle(self, knee_flexion_rad: np.ndarray | float) -> np.ndarray:
        """tau(theta): vector from mid-pelvis to ankle joint centre, world, m."""
        geo = self.packed()
        theta = np.ascontiguousarray(np.broadcast_to(np.asarray(knee_flexion_rad, float), (len(geo),)))
        return self._out(_tau_many(geo, theta, False))

    def pelvis_to_ankle_derivative(self, knee_flexion_rad: np.ndarray | float) -> np.ndarray:
        """d tau / d theta, m/rad."""
        geo = self.packed()
        theta = np.ascontiguousarray(np.broadcast_to(np.asarray(knee_flexion_rad, float), (len(geo),)))
        return self._out(_tau_many(geo, theta, True))

    def knee_angle_roots(self, distance_m: np.ndarray | float,
                         paper: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Both knee angles that give a pelvis-ankle distance (:func:`knee_roots`), rad.

        ``paper=True``: the paper's roots folded into [0, 90] deg (:func:`knee_roots_paper`).
        """
        geo = self.packed()
        d = np.ascontiguousarray(np.broadcast_to(np.asarray(distance_m, float), (len(geo),)))
        r1, r2, clamped = _roots_many(geo, d, paper)
        if self._single:
            return r1[0], r2[0], clamped[0]
        return r1, r2, clamped

    def knee_angle_from_distance(self, distance_m: float, predicted_knee_rad: float,
                                 limits_rad: tuple[float, float] | None = None, paper: bool = False) -> float:
        """The knee angle pseudo-measurement of spec 4.1 for one sample (:func:`knee_from_distance`), rad."""
        lo, hi = self.knee_limits_rad if limits_rad is None else limits_rad
        return float(knee_from_distance(self.packed()[0], float(distance_m), float(predicted_knee_rad), lo, hi,
                                        paper, ROOT_TOLERANCE_RAD))

    # ---------------------------------------------------------------- constraints (spec 5)
    def thigh_vector(self, mid_pelvis: np.ndarray, ankle: np.ndarray) -> np.ndarray:
        """f(x): knee-to-hip vector implied by the state positions, world, m."""
        geo = self.packed()
        return self._out(_positions_many(geo, self._points(mid_pelvis, len(geo)), self._points(ankle, len(geo)), 0))

    def knee_angle(self, mid_pelvis: np.ndarray, ankle: np.ndarray) -> np.ndarray:
        """Knee flexion (rad) implied by the state positions."""
        geo = self.packed()
        return self._out(_positions_many(geo, self._points(mid_pelvis, len(geo)), self._points(ankle, len(geo)),
                                         1), scalar=True)

    def hinge_residual(self, mid_pelvis: np.ndarray, ankle: np.ndarray) -> np.ndarray:
        """a . f + a . v0 (m): zero when the thigh is perpendicular to the knee axis like the model's."""
        geo = self.packed()
        return self._out(_positions_many(geo, self._points(mid_pelvis, len(geo)), self._points(ankle, len(geo)),
                                         2), scalar=True)

    def knee_angle_gradient(self, mid_pelvis: np.ndarray, ankle: np.ndarray) -> np.ndarray:
        """d theta / d p_MP (rad/m); d theta / d p_A is its negative."""
        geo = self.packed()
        return self._out(_positions_many(geo, self._points(mid_pelvis, len(geo)), self._points(ankle, len(geo)),
                                         3))
