"""Relative pose of two flat-port cameras: the linear 16-point method of the varifocal model.

"A pixel-wise varifocal camera model ... flat housings" §5. Each camera looks
through its own, already calibrated, flat port (:class:`FlatPortHousing`).
Every pixel's water ray, extended backwards, meets the port axis at the
pixel-wise virtual centre (§4.1, eq. 4-8). In the *virtual frame* of a camera
(origin where the axis pierces the outer port surface ``S_g``, ``Z`` along the
axis, :func:`axis_frame`) that centre is ``o = (0, 0, -f)`` with ``f = D - z_c(p)``
(``FlatPortHousing.axis_crossing``) and the ray direction is ``v_w``.

With ``X_1 = R X_2 + T`` between the virtual frames, a correspondence's two rays
meet (eq. 19), so ``v_w``, ``R v'_w`` and ``R o' + T - o`` are coplanar (eq. 20)::

    v_w . ((R o' + T - o) x R v'_w) = 0
    <=>  l^T E_v l' = 0,   l = (x_v, y_v, z_v, f x_v, f y_v)          (eq. 21)

    E_v = [ [T]x R          | -R e_2   R e_1 ]      rows/cols 1-3: [T]x R
          [ -e_2^T R        |    0       0   ]      row 4, 5:  -(row 2), row 1 of R
          [  e_1^T R        |    0       0   ]      col 4, 5:  -(col 2), col 1 of R

(``[T]x`` the cross-product matrix; the printed matrix of the paper has
typesetting slips in its 3x3 block, which is ``[T]x R``: expand eq. 20 with
``o = -f e_3``.) The unknowns are the 9 entries of ``[T]x R`` and the 8
entries ``r_11 r_12 r_13 r_21 r_22 r_23 r_31 r_32`` of ``R`` (``r_33`` never
appears): 17 unknowns up to scale, so 16 correspondences (§5). The null vector
of the stacked ``kron(l, l')`` rows gives them; the scale is fixed by the unit
rows of ``R``, ``r_3 = r_1 x r_2``, the nearest rotation is taken, the sign by
cheirality, and ``T`` by least squares on ``[T]x = E R^T``. Finally the pose
is mapped from the virtual frames back to the camera optical frames.

A generic generalised-epipolar (Pless 2003) 18-unknown solve in the camera
frames, :func:`linear_extrinsics_plucker`, is a cross-check: for axial cameras
its null space has the extra known vector ``(E, R) = (0, n_1 n_2^T)`` (Li,
Hartley & Kim 2008), which is projected out.

Conditioning (measured in ``test/calibration/test_extrinsics.py``: 13 mm ports,
80 points 0.5-2 m away, f = 800 px, 0.276 m baseline). The R and ``f`` columns of
the design matrix differ only through the spread of the virtual centres along
the axis (under a millimetre over a +-35 deg field): a central camera has none.
So §5 as printed is exact on exact data (1e-11) but its ``R`` from the E_v
entries degrades by a decade per decade of pixel noise: 0.025 deg at 1e-4 px,
2.4 deg at 1e-2 px, tens of degrees at 0.1 px. ``rotation='essential'`` takes
``R`` (and the direction of ``T``) from the 3x3 block instead, an ordinary
essential matrix of the centred virtual frames: 0.02 / 0.09 / 0.18 deg at
0.1 / 0.5 / 1 px. ``|T|`` itself stays weakly observable at any noise level
(Cramer-Rao sigma > 10 % at 0.5 px from correspondences alone); a known
distance between points fixes it (:func:`initial_extrinsics`,
:mod:`extrinsics_refine`).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..geometry.flat_port import FlatPortHousing
from .errors import CalibrationError

MIN_CORRESPONDENCES = 16
_N_UNKNOWNS = 17


class ExtrinsicsInputError(CalibrationError):
    """Correspondences the extrinsic calibration cannot use (the message names the cause)."""


class DegenerateConfigurationError(ExtrinsicsInputError):
    """The correspondences do not determine the relative pose (e.g. all near the axis, pure rotation)."""


# ------------------------------------------------------------------ frames
def axis_frame(normal: np.ndarray) -> np.ndarray:
    """Rotation ``Q`` (3, 3) from a camera optical frame to its virtual frame: ``Q n = e_3``.

    Rows are ``(e_x, e_y, n)``; ``e_x`` is the camera x axis made orthogonal to
    ``n`` (or the y axis when ``n`` is nearly along x).
    """
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    ex = a - (a @ n) * n
    ex /= np.linalg.norm(ex)
    return np.stack([ex, np.cross(n, ex), n])


def virtual_to_camera_pose(R_v: np.ndarray, T_v: np.ndarray, housing_1: FlatPortHousing,
                           housing_2: FlatPortHousing) -> tuple[np.ndarray, np.ndarray]:
    """Pose between virtual frames -> pose between camera optical frames (``X_c1 = R X_c2 + T``).

    Virtual frame ``X_v = Q (X_c - D n)`` (origin on ``S_g``).
    """
    q1, q2 = axis_frame(housing_1.normal), axis_frame(housing_2.normal)
    R = q1.T @ R_v @ q2
    T = q1.T @ T_v + housing_1.total_thickness * housing_1.normal - housing_2.total_thickness * (R @ housing_2.normal)
    return R, T


def camera_to_virtual_pose(R: np.ndarray, T: np.ndarray, housing_1: FlatPortHousing,
                           housing_2: FlatPortHousing) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`virtual_to_camera_pose`."""
    q1, q2 = axis_frame(housing_1.normal), axis_frame(housing_2.normal)
    R_v = q1 @ R @ q2.T
    T_v = q1 @ (housing_2.total_thickness * (R @ housing_2.normal) + T - housing_1.total_thickness * housing_1.normal)
    return R_v, T_v


# ----------------------------------------------------------- back-projection
@dataclass(frozen=True)
class VarifocalRays:
    """Water rays of one camera's pixels, in the camera optical frame and the varifocal form.

    Attributes:
        origins: (N, 3) where the rays leave the outer port surface (camera frame).
        directions: (N, 3) unit directions in water (camera frame).
        focal: (N,) pixel-wise focal length ``f`` (eq. 6-8): the virtual centre is
            ``D n - f n`` in the camera frame, ``(0, 0, -f)`` in the virtual frame.
        lines: (N, 5) ``l = (v_w, f x_v, f y_v)`` of eq. 21, ``v_w`` in the virtual frame.
    """

    origins: np.ndarray
    directions: np.ndarray
    focal: np.ndarray
    lines: np.ndarray


def varifocal_rays(rays: np.ndarray, housing: FlatPortHousing, *, name: str = 'rays') -> VarifocalRays:
    """Unit camera rays (N, 3) -> :class:`VarifocalRays` through ``housing``.

    Raises:
        ExtrinsicsInputError: a ray is not finite, or misses / is totally reflected in the port.
    """
    r = np.asarray(rays, dtype=np.float64)
    if r.ndim != 2 or r.shape[1] != 3:
        raise ExtrinsicsInputError(f'{name} must have shape (N, 3), got {r.shape}')
    bad = ~np.isfinite(r).all(axis=1)
    if bad.any():
        raise ExtrinsicsInputError(f'{name}: {int(bad.sum())} rays are not finite (first index {int(np.argmax(bad))})')
    norm = np.linalg.norm(r, axis=1)
    if np.any(norm < 1e-12):
        raise ExtrinsicsInputError(f'{name}: zero-length ray at index {int(np.argmax(norm < 1e-12))}')
    r = r / norm[:, None]
    if housing.num_layers == 0:
        raise ExtrinsicsInputError(f'{name}: the housing has no layers (a central camera): no varifocal model')
    origins, directions, valid = housing.backproject(r)
    if not valid.all():
        raise ExtrinsicsInputError(
            f'{name}: {int((~valid).sum())} rays miss the port or are totally reflected '
            f'(first index {int(np.argmax(~valid))})')
    n = housing.normal
    p = housing.outer_index * np.linalg.norm(np.cross(directions, n), axis=1)
    focal = housing.total_thickness - housing.axis_crossing(p)
    v = directions @ axis_frame(n).T
    lines = np.concatenate([v, focal[:, None] * v[:, :2]], axis=1)
    return VarifocalRays(origins, directions, focal, lines)


# -------------------------------------------------------------- the E_v map
def _ev_basis() -> np.ndarray:
    """(25, 17) ``M`` with ``vec(E_v) = M x``, ``x = (vec([T]x R), r11 r12 r13 r21 r22 r23 r31 r32)``."""
    cols = []
    for k in range(_N_UNKNOWNS):
        x = np.zeros(_N_UNKNOWNS)
        x[k] = 1.0
        cols.append(ev_matrix(x).ravel())
    return np.stack(cols, axis=1)


def ev_matrix(x: np.ndarray) -> np.ndarray:
    """The 5x5 ``E_v`` of eq. 21 from its 17 unknowns (module docstring order)."""
    e = np.zeros((5, 5))
    e[:3, :3] = np.asarray(x[:9]).reshape(3, 3)
    r11, r12, r13, r21, r22, r23, r31, r32 = x[9:17]
    e[3, :3] = (-r21, -r22, -r23)
    e[4, :3] = (r11, r12, r13)
    e[:3, 3] = (-r12, -r22, -r32)
    e[:3, 4] = (r11, r21, r31)
    return e


def ev_unknowns(R_v: np.ndarray, T_v: np.ndarray) -> np.ndarray:
    """The 17 unknowns of the true ``E_v`` (for tests and residuals)."""
    return np.concatenate([(skew(T_v) @ R_v).ravel(), R_v[0], R_v[1], R_v[2, :2]])


_EV_BASIS = _ev_basis()


def skew(t: np.ndarray) -> np.ndarray:
    """``[t]x`` (3, 3)."""
    return np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])


def null_vector(a: np.ndarray) -> np.ndarray:
    """Unit right singular vector of the smallest singular value of ``a`` (M, K), also for M < K."""
    if a.shape[0] < a.shape[1]:
        a = np.concatenate([a, np.zeros((a.shape[1] - a.shape[0], a.shape[1]))])
    return np.linalg.svd(a, full_matrices=False)[2][-1]


def nearest_rotation(m: np.ndarray) -> np.ndarray:
    """The rotation closest to ``m`` (3, 3) in Frobenius norm."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


# ---------------------------------------------------------------- guards
def _check_pairs(rays_1: np.ndarray, rays_2: np.ndarray, minimum: int) -> None:
    a, b = np.asarray(rays_1), np.asarray(rays_2)
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != 3 or b.shape[1] != 3:
        raise ExtrinsicsInputError(f'rays_1 and rays_2 must have shape (N, 3), got {a.shape} and {b.shape}')
    if a.shape[0] != b.shape[0]:
        raise ExtrinsicsInputError(f'rays_1 and rays_2 must pair up: {a.shape[0]} vs {b.shape[0]} rays')
    if a.shape[0] < minimum:
        raise ExtrinsicsInputError(f'too few correspondences: {a.shape[0]} < {minimum}')


def homography_rms_deg(d1: np.ndarray, d2: np.ndarray) -> float:
    """RMS angle (degrees) left by the DLT homography ``d1 ~ H d2`` between unit directions (N, 3)."""
    z = np.zeros((len(d1), 3))
    a = np.concatenate([np.concatenate([z, -d1[:, 2:3] * d2, d1[:, 1:2] * d2], axis=1),
                        np.concatenate([d1[:, 2:3] * d2, z, -d1[:, 0:1] * d2], axis=1)])
    H = null_vector(a).reshape(3, 3)
    hd = d2 @ H.T
    hd /= np.maximum(np.linalg.norm(hd, axis=1), 1e-300)[:, None]
    cos = np.abs(np.einsum('ni,ni->n', hd, d1))
    return float(np.degrees(np.sqrt(np.mean(np.arccos(np.clip(cos, -1.0, 1.0)) ** 2))))


def _check_geometry(vr_1: VarifocalRays, vr_2: VarifocalRays, *, min_focal_spread: float,
                    min_parallax_deg: float, min_homography_deg: float) -> None:
    """Degenerate configurations named before solving (module docstring, 'Conditioning')."""
    for k, vr in ((1, vr_1), (2, vr_2)):
        spread = float(np.ptp(vr.focal) / np.mean(vr.focal))
        if spread < min_focal_spread:
            theta = float(np.degrees(np.max(np.arccos(np.clip(vr.lines[:, 2], -1.0, 1.0)))))
            raise DegenerateConfigurationError(
                f'degenerate: camera {k} rays all within {theta:.2f} deg of the port axis (virtual centres '
                f'spread {spread:.1e} < {min_focal_spread:.0e} of f): a central camera, the baseline is unobservable')
    # pure rotation: one rotation maps every camera-2 water direction onto its camera-1 partner
    d1, d2 = vr_1.directions, vr_2.directions
    u, _, vt = np.linalg.svd(d1.T @ d2)
    rot = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    ang = np.arccos(np.clip(np.einsum('ni,ni->n', d1, d2 @ rot.T), -1.0, 1.0))
    rms = float(np.degrees(np.sqrt(np.mean(ang * ang))))
    if rms < min_parallax_deg:
        raise DegenerateConfigurationError(
            f'degenerate: a pure rotation explains the ray pairs to {rms:.3g} deg rms (< {min_parallax_deg} deg): '
            'no baseline parallax (pure rotation or points too far)')
    h_rms = homography_rms_deg(d1, d2)
    if h_rms < min_homography_deg:
        raise DegenerateConfigurationError(
            f'degenerate: a homography explains the ray pairs to {h_rms:.3g} deg rms (< {min_homography_deg} deg): '
            'the points lie on one plane (use several board poses) or the parallax is too small')


# ------------------------------------------------------------ triangulation
def triangulate(o1: np.ndarray, d1: np.ndarray, o2: np.ndarray, d2: np.ndarray) -> tuple[np.ndarray, ...]:
    """Midpoints of the closest approach of two ray sets (all (N, 3), one frame).

    Returns ``(points (N, 3), lambda_1 (N,), lambda_2 (N,), gap (N,))``: the
    ray parameters of the closest points and the distance between them.
    """
    w = o1 - o2
    b = np.einsum('ni,ni->n', d1, d2)
    dw1 = np.einsum('ni,ni->n', d1, w)
    dw2 = np.einsum('ni,ni->n', d2, w)
    den = 1.0 - b * b
    den = np.where(np.abs(den) < 1e-15, 1e-15, den)
    lam1 = (b * dw2 - dw1) / den
    lam2 = (dw2 - b * dw1) / den
    p1 = o1 + lam1[:, None] * d1
    p2 = o2 + lam2[:, None] * d2
    return 0.5 * (p1 + p2), lam1, lam2, np.linalg.norm(p1 - p2, axis=1)


def triangulate_pose(vr_1: VarifocalRays, vr_2: VarifocalRays, R: np.ndarray,
                     T: np.ndarray) -> tuple[np.ndarray, ...]:
    """:func:`triangulate` of the water rays with camera 2 at ``(R, T)`` in camera 1 (camera-1 frame)."""
    return triangulate(vr_1.origins, vr_1.directions, vr_2.origins @ R.T + T, vr_2.directions @ R.T)


# ------------------------------------------------------------ linear solves
def _pose_from_unknowns(x: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """Both sign choices of the null vector -> ``(R_v, T_v)`` candidates."""
    out = []
    for sign in (1.0, -1.0):
        y = sign * x
        r1, r2 = y[9:12], y[12:15]
        scale = np.sqrt(0.5 * (r1 @ r1 + r2 @ r2))
        m = np.stack([r1, r2, np.cross(r1, r2) / scale]) / scale
        m[2, :2] = 0.5 * (m[2, :2] + y[15:17] / scale)  # the measured r31, r32 with the cross product's
        R = nearest_rotation(m)
        E = y[:9].reshape(3, 3) / scale
        # [T]x = E R^T in least squares: its skew part
        out.append((R, _skew_part(E @ R.T)))
    return out


def _pick_by_cheirality(candidates: list[tuple[np.ndarray, np.ndarray]], vr_1: VarifocalRays,
                        vr_2: VarifocalRays) -> tuple[np.ndarray, np.ndarray]:
    best, best_score = candidates[0], -np.inf
    for R, T in candidates:
        _, l1, l2, gap = triangulate_pose(vr_1, vr_2, R, T)
        front = int(np.count_nonzero((l1 > 0) & (l2 > 0)))
        score = front - 1e-6 * float(np.median(gap))
        if score > best_score:
            best, best_score = (R, T), score
    return best


def linear_extrinsics_16pt(
    rays_1: np.ndarray,
    rays_2: np.ndarray,
    housing_1: FlatPortHousing,
    housing_2: FlatPortHousing,
    *,
    normalize: bool = True,
    rotation: str = 'paper',
    check_degenerate: bool = True,
    min_focal_spread: float = 1e-3,
    min_parallax_deg: float = 0.05,
    min_homography_deg: float = 0.2,
) -> tuple[np.ndarray, np.ndarray]:
    """Pose ``(R (3, 3), T (3,))`` of camera 2 in camera 1 (``X_1 = R X_2 + T``) by §5.

    Args:
        rays_1, rays_2: (N, 3) unit camera rays (optical frames) of N >= 16
            corresponding pixels, e.g. ``LensModel.pixel_to_ray``.
        housing_1, housing_2: the cameras' calibrated flat ports.
        normalize: centre ``f`` on its mean (the virtual frames shifted along
            their axes) and scale the ``f x, f y`` entries by the rms of the
            centred ``f``, like Hartley's normalisation (the same solution on
            exact data; see :func:`linear_extrinsics_varifocal`).
        rotation: ``'paper'`` (R from its 8 entries of E_v, §5) or ``'essential'``
            (from the ``[T]x R`` block; see :func:`linear_extrinsics_varifocal`).
        check_degenerate: raise on the degenerate configurations below.
        min_focal_spread: least ``ptp(f) / mean(f)`` per camera (rays near the axis).
        min_parallax_deg: least rms angle a pure rotation leaves between the ray pairs.
        min_homography_deg: least rms angle a homography leaves (:func:`homography_rms_deg`):
            the linear methods need points off one plane (a single board view is
            degenerate for them, as for the pinhole 8-point; noise-free it is rank 16
            but with singular values ~1e-10).

    Raises:
        ExtrinsicsInputError: too few / unpaired / non-finite rays, rays missing the port.
        DegenerateConfigurationError: all rays near the axis, pure rotation, or one plane of points.
    """
    _check_pairs(rays_1, rays_2, MIN_CORRESPONDENCES)
    vr_1 = varifocal_rays(rays_1, housing_1, name='rays_1')
    vr_2 = varifocal_rays(rays_2, housing_2, name='rays_2')
    if check_degenerate:
        _check_geometry(vr_1, vr_2, min_focal_spread=min_focal_spread, min_parallax_deg=min_parallax_deg,
                        min_homography_deg=min_homography_deg)
    R_v, T_v = linear_extrinsics_varifocal(vr_1, vr_2, normalize=normalize, rotation=rotation)
    return virtual_to_camera_pose(R_v, T_v, housing_1, housing_2)


def linear_extrinsics_varifocal(vr_1: VarifocalRays, vr_2: VarifocalRays, *,
                                normalize: bool = True, rotation: str = 'paper') -> tuple[np.ndarray, np.ndarray]:
    """The §5 solve on back-projected rays: ``(R_v, T_v)`` between the *virtual* frames.

    With ``normalize`` the virtual frames are first shifted along their axes to
    the mean virtual centre (``f -> f - mean f``, the ``T`` of the shifted frames is
    mapped back exactly) and the ``f x, f y`` entries scaled by the rms of the
    centred ``f``; E_v keeps its form (eq. 21) in any frame with the centre on the axis.

    ``rotation='paper'`` takes ``R`` from its 8 entries in ``E_v`` (§5);
    ``'essential'`` from the 3x3 block ``[T]x R`` (an essential matrix of the
    shifted frames, Hartley & Zisserman 9.6.2; ``|T| = |G|_F / (sqrt 2 s)`` with ``s``
    the scale of the R entries; the four candidates are decided by cheirality),
    which is far less noise-sensitive when the ports are thin.
    """
    if rotation not in ('paper', 'essential'):
        raise ValueError(f"rotation must be 'paper' or 'essential', got {rotation!r}")
    l1, l2 = vr_1.lines.copy(), vr_2.lines.copy()
    c1 = float(np.mean(vr_1.focal)) if normalize else 0.0
    c2 = float(np.mean(vr_2.focal)) if normalize else 0.0
    d1, d2 = vr_1.focal - c1, vr_2.focal - c2
    s = float(np.sqrt(0.5 * (np.mean(d1 * d1) + np.mean(d2 * d2)))) if normalize else 1.0
    l1[:, 3:] = (d1 / s)[:, None] * l1[:, :2]
    l2[:, 3:] = (d2 / s)[:, None] * l2[:, :2]
    design = np.einsum('ni,nj->nij', l1, l2).reshape(len(l1), 25) @ _EV_BASIS
    col = np.linalg.norm(design, axis=0)
    col = np.where(col > 0.0, col, 1.0)
    x = null_vector(design / col) / col
    x[9:] /= s  # diag(1,1,1,s,s) E_v diag(1,1,1,s,s) carries s on every R entry
    if rotation == 'essential':
        # G = [T]x R of the shifted frames; |T| from |G|_F = sqrt(2) |T| with the scale the R entries give
        G = x[:9].reshape(3, 3)
        scale = float(np.sqrt(0.5 * (x[9:12] @ x[9:12] + x[12:15] @ x[12:15])))
        size = float(np.linalg.norm(G)) / (np.sqrt(2.0) * scale)
        poses = [(R, size * t) for R, t in essential_decompose(G)]
    else:
        poses = _pose_from_unknowns(x)
    # shifted frames: X_v = X_v~ - c e_3 (the centre (0,0,-f) becomes (0,0,-(f - c)))
    e3 = np.array([0.0, 0.0, 1.0])
    cands = [(R, T - c1 * e3 + c2 * (R @ e3)) for R, T in poses]
    return _pick_by_cheirality(cands, vr_1, vr_2)


def _skew_part(s: np.ndarray) -> np.ndarray:
    """``t`` minimising ``|[t]x - s|_F`` for a 3x3 ``s``."""
    return 0.5 * np.array([s[2, 1] - s[1, 2], s[0, 2] - s[2, 0], s[1, 0] - s[0, 1]])


def essential_decompose(G: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The four ``(R, t)`` (``t`` unit) of an essential matrix ``G ~ [t]x R`` (Hartley & Zisserman 9.6.2)."""
    u, _, vt = np.linalg.svd(G)
    if np.linalg.det(u) < 0:
        u = -u
    if np.linalg.det(vt) < 0:
        vt = -vt
    w = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    out = []
    for R in (u @ w @ vt, u @ w.T @ vt):
        for t in (u[:, 2], -u[:, 2]):
            out.append((R, t))
    return out


def translation_given_rotation(vr_1: VarifocalRays, vr_2: VarifocalRays, R_v: np.ndarray) -> np.ndarray:
    """``T_v`` (3,) by linear least squares on eq. 20 with ``R_v`` known (virtual frames).

    ``T . (R v' x v) = -v . ((R o' - o) x R v')`` with ``o = (0, 0, -f)``: inhomogeneous in
    ``T`` through the virtual centres, so the scale is determined (weakly, see 'Conditioning').
    """
    v1, v2 = vr_1.lines[:, :3], vr_2.lines[:, :3] @ R_v.T
    o1 = np.zeros_like(v1)
    o1[:, 2] = -vr_1.focal
    o2 = np.zeros_like(v1)
    o2[:, 2] = -vr_2.focal
    a = np.cross(v2, v1)
    b = -np.einsum('ni,ni->n', v1, np.cross(o2 @ R_v.T - o1, v2))
    w = 1.0 / np.maximum(np.linalg.norm(a, axis=1), 1e-12)
    return np.linalg.lstsq(a * w[:, None], b * w, rcond=None)[0]


def central_essential(vr_1: VarifocalRays, vr_2: VarifocalRays) -> tuple[np.ndarray, np.ndarray]:
    """``(R_v, t_v)`` (``t_v`` unit) from the 8-point essential matrix of the water directions.

    The central approximation of the varifocal model (every ray through its camera's
    mean virtual centre): well conditioned in ``R`` and the direction of ``T``, blind
    to ``|T|``. The frames are the virtual frames shifted to the mean centres.
    """
    a = np.einsum('ni,nj->nij', vr_1.lines[:, :3], vr_2.lines[:, :3]).reshape(-1, 9)
    G = null_vector(a).reshape(3, 3)
    best, best_score = None, -1
    c1, c2 = np.zeros_like(vr_1.lines[:, :3]), np.zeros_like(vr_2.lines[:, :3])
    for R, t in essential_decompose(G):
        _, l1, l2, _ = triangulate(c1, vr_1.lines[:, :3], c2 + t, vr_2.lines[:, :3] @ R.T)
        score = int(np.count_nonzero((l1 > 0) & (l2 > 0)))
        if score > best_score:
            best, best_score = (R, t), score
    return best  # type: ignore[return-value]


def initial_extrinsics(
    rays_1: np.ndarray,
    rays_2: np.ndarray,
    housing_1: FlatPortHousing,
    housing_2: FlatPortHousing,
    *,
    known_distances: Sequence[tuple[int, int, float]] = (),
    check_degenerate: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """A start for refinement that survives pixel noise: ``(R, T)`` camera 2 in camera 1.

    Candidates: the §5 linear pose with ``R`` from its entries (``rotation='paper'``) and
    from the essential block (``'essential'``), and the central essential matrix
    (:func:`central_essential`) with the §5 ``|T|``. With ``known_distances`` ``(i, j, d)``
    each candidate's baseline is first rescaled so the triangulated distances match (median
    ratio): the §5 ``|T|`` can be far off (a near-zero one made every candidate's gap
    meaningless). The one whose triangulated rays pass closest (median angular gap) wins.
    """
    _check_pairs(rays_1, rays_2, MIN_CORRESPONDENCES)
    vr_1 = varifocal_rays(rays_1, housing_1, name='rays_1')
    vr_2 = varifocal_rays(rays_2, housing_2, name='rays_2')
    if check_degenerate:
        _check_geometry(vr_1, vr_2, min_focal_spread=1e-3, min_parallax_deg=0.05, min_homography_deg=0.2)
    R_lin, T_lin = virtual_to_camera_pose(*linear_extrinsics_varifocal(vr_1, vr_2), housing_1, housing_2)
    R_ess, T_ess = virtual_to_camera_pose(*linear_extrinsics_varifocal(vr_1, vr_2, rotation='essential'),
                                          housing_1, housing_2)
    c1, c2 = float(np.mean(vr_1.focal)), float(np.mean(vr_2.focal))
    R_c, t_c = central_essential(vr_1, vr_2)
    e3 = np.array([0.0, 0.0, 1.0])
    scale = max(float(np.linalg.norm(T_lin)), 1e-6)
    R_e, T_e = virtual_to_camera_pose(R_c, scale * t_c - c1 * e3 + c2 * (R_c @ e3), housing_1, housing_2)

    def gap(R: np.ndarray, T: np.ndarray) -> float:
        _, l1, l2, g = triangulate_pose(vr_1, vr_2, R, T)
        return float(np.median(g / np.maximum(np.abs(l1), 1e-9))) + float(np.mean((l1 <= 0) | (l2 <= 0)))

    def scaled(R: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The baseline rescaled (about the virtual centres) so the triangulated distances match."""
        X = triangulate_pose(vr_1, vr_2, R, T)[0]
        ii, jj, dd = (np.array(v) for v in zip(*known_distances))
        ratio = np.median(dd / np.linalg.norm(X[ii.astype(int)] - X[jj.astype(int)], axis=1))
        if not np.isfinite(ratio) or ratio <= 0:
            return R, T
        R_v, T_v = camera_to_virtual_pose(R, T, housing_1, housing_2)
        T_s = T_v + c1 * e3 - c2 * (R_v @ e3)
        return R, virtual_to_camera_pose(R_v, ratio * T_s - c1 * e3 + c2 * (R_v @ e3), housing_1, housing_2)[1]

    candidates = [(R_ess, T_ess), (R_lin, T_lin), (R_e, T_e)]
    if known_distances:  # compare the candidates at the board's scale: the §5 |T| can be far off
        candidates = [scaled(R, T) for R, T in candidates]
    return min(candidates, key=lambda p: gap(*p))


def linear_extrinsics_plucker(
    rays_1: np.ndarray,
    rays_2: np.ndarray,
    housing_1: FlatPortHousing,
    housing_2: FlatPortHousing,
) -> tuple[np.ndarray, np.ndarray]:
    """Cross-check: generalised epipolar constraint in Pluecker form (Pless 2003), camera frames.

    ``q_1^T E q_2 + q_1^T R m_2 + m_1^T R q_2 = 0`` with ``q`` the water direction,
    ``m = o x q`` the moment, ``E = [T]x R``: 18 unknowns. For axial cameras the
    null space also holds ``(0, n_1 n_2^T)`` (every moment is orthogonal to its axis;
    Li, Hartley & Kim 2008), which is projected out; the remaining null vector is
    ``s (E, R + beta n_1 n_2^T)``, i.e. only ``r_33`` of the virtual-frame rotation is
    lost, exactly as in §5, and is restored the same way. Returns ``(R, T)`` as
    :func:`linear_extrinsics_16pt` (no degeneracy checks beyond the input guards).
    """
    _check_pairs(rays_1, rays_2, MIN_CORRESPONDENCES + 1)
    vr_1 = varifocal_rays(rays_1, housing_1, name='rays_1')
    vr_2 = varifocal_rays(rays_2, housing_2, name='rays_2')
    q1, q2 = vr_1.directions, vr_2.directions
    m1, m2 = np.cross(vr_1.origins, q1), np.cross(vr_2.origins, q2)
    n = len(q1)
    design = np.concatenate([np.einsum('ni,nj->nij', q1, q2).reshape(n, 9),
                             (np.einsum('ni,nj->nij', q1, m2) + np.einsum('ni,nj->nij', m1, q2)).reshape(n, 9)],
                            axis=1)
    spur = np.concatenate([np.zeros(9), np.outer(housing_1.normal, housing_2.normal).ravel()])
    spur /= np.linalg.norm(spur)
    basis = np.linalg.svd(np.eye(18) - np.outer(spur, spur))[0][:, :17]  # orthonormal complement of spur
    y = null_vector(design @ basis)
    x = basis @ y
    E_c, R_c = x[:9].reshape(3, 3), x[9:].reshape(3, 3)
    q1f, q2f = axis_frame(housing_1.normal), axis_frame(housing_2.normal)
    R_v = q1f @ R_c @ q2f.T
    cands = []
    for sign in (1.0, -1.0):
        r1, r2 = sign * R_v[0], sign * R_v[1]
        scale = np.sqrt(0.5 * (r1 @ r1 + r2 @ r2))
        m = np.stack([r1, r2, np.cross(r1, r2) / scale]) / scale
        m[2, :2] = 0.5 * (m[2, :2] + sign * R_v[2, :2] / scale)
        R = q1f.T @ nearest_rotation(m) @ q2f
        s_ = sign * E_c @ R.T / scale
        T = 0.5 * np.array([s_[2, 1] - s_[1, 2], s_[0, 2] - s_[2, 0], s_[1, 0] - s_[0, 1]])
        cands.append((R, T))
    return _pick_by_cheirality(cands, vr_1, vr_2)


def pinhole_extrinsics(rays_1: np.ndarray, rays_2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Baseline ignoring the ports: 8-point essential matrix of the camera rays (N, 3) each.

    Returns ``(R, t)`` with ``t`` a *unit* vector (a central camera has no scale).
    """
    _check_pairs(rays_1, rays_2, 8)
    a = np.asarray(rays_1, dtype=np.float64)
    b = np.asarray(rays_2, dtype=np.float64)
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise ExtrinsicsInputError('rays_1 / rays_2 are not finite')
    G = null_vector(np.einsum('ni,nj->nij', a, b).reshape(len(a), 9)).reshape(3, 3)
    zero = np.zeros_like(a)
    best, best_score = None, -1
    for R, t in essential_decompose(G):
        _, l1, l2, _ = triangulate(zero, a, zero + t, b @ R.T)
        score = int(np.count_nonzero((l1 > 0) & (l2 > 0)))
        if score > best_score:
            best, best_score = (R, t), score
    return best  # type: ignore[return-value]
