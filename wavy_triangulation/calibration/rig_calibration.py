"""A whole rig from checkerboard views: each camera's port, then the cameras' relative pose.

Per camera (Agrawal et al. 2012), from the views in which it found the board:

1. per view, the port axis, board rotation and translation orthogonal to the axis from the
   coplanarity constraint of the planar grid (§6.1, ``axis.axis_planar``);
2. per view, the layer thicknesses and the axial translation, linearly (§4), choosing the
   rotation candidate with positive thicknesses (``layers.choose_rotation``);
3. all views together: the views' axes averaged, the thicknesses' median as the start, then
   the reprojection error in pixels minimised over the axis, the thicknesses and every board
   pose (§5, ``refine.refine_housing``).

The rig: by default each shared board pose's two refined camera poses composed (chordal mean
rotation, mean translation), then, for two cameras, both ports, the rig and every board pose
refined together (``stereo_refine``: one board pose seen by both cameras pins the baseline);
or (``extrinsics='varifocal'``) the pixel-wise varifocal model's
§5: the board corners both cameras saw at the same pose as correspondences, the linear
16-point solve as the start, the refractive reprojection error as the refinement and the
board's square as the scale (``extrinsics_refine.calibrate_extrinsics``).

Central cameras (every index 1: no refraction) have no port to calibrate: the board poses
then come from OpenCV's PnP and the port is reported as none.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from ..errors import GeometryError
from ..geometry import FlatPortHousing, LensModel
from .axis import axis_planar
from .board import Board, align_orders
from .errors import CalibrationError
from .extrinsics_refine import ExtrinsicsResult, calibrate_extrinsics
from .layers import choose_rotation
from .refine import BoardPose, RefineResult, refine_housing
from .stereo_refine import refine_stereo
from .uncertainty import PortUncertainty


@dataclass(frozen=True)
class CameraCalibration:
    """One camera's result: its ``housing``, the board ``poses`` of the ``views`` it used (view
    indices), the per-view RMS reprojection error (px), the per-view linear estimates
    (``linear_axes`` (V, 3), ``linear_distances`` (V, k)) the refinement started from, and
    the standard errors of the port (``uncertainty``; None for a central camera). After the
    joint two-camera refinement every field but the linear estimates and ``refine`` is the
    joint result's."""

    housing: FlatPortHousing
    views: tuple[int, ...]
    poses: tuple[BoardPose, ...]
    rms_px: np.ndarray
    linear_axes: np.ndarray
    linear_distances: np.ndarray
    refine: RefineResult | None
    uncertainty: PortUncertainty | None = None


def _central(indices: Sequence[float]) -> bool:
    return bool(np.allclose(indices, indices[0], rtol=0.0, atol=1e-12))


def _pnp_poses(pixels: Sequence[np.ndarray], pts: np.ndarray, lens: LensModel) -> list[BoardPose]:
    """Pinhole board poses (OpenCV PnP, refraction ignored): a start inside the refinement's basin."""
    poses = []
    for u in pixels:
        ok, rvec, tvec = cv2.solvePnP(pts, u, lens.K.copy(), _opencv_distortion(lens).copy())
        if not ok:
            raise CalibrationError('OpenCV could not fit a board pose to the corners')
        poses.append(BoardPose(cv2.Rodrigues(rvec)[0], tvec.ravel()))
    return poses


def calibrate_camera(corners: Sequence[np.ndarray | None], board: Board, lens: LensModel,
                     indices: Sequence[float], *, nominal_distances: Sequence[float] | None = None,
                     refine_index: bool = False, fixed_layers: Sequence[int] = ()) -> CameraCalibration:
    """The port and board poses of one camera from its corners per view (None = board not found).

    Starts of the refinement: the linear estimates (module docstring) where the views give
    feasible ones, and ``nominal_distances`` (the port as designed, axis along the optical
    axis, pinhole board poses) when given; the refinement from each runs and the lower
    reprojection error wins. A thin port seen from far has a faint refractive signature: the
    linear thickness step is then often infeasible under sub-pixel corner noise. With
    ``refine_index`` the outer medium's index (the water's) is refined too; ``fixed_layers``
    keep their nominal thickness (they must then be given): in a Case-3 port the glass
    thickness trades off against the air gap and is barely observable (Agrawal §7). Nominal
    thicknesses are also a weak prior (``refine.PRIOR_LOG_SD``): a thickness the views do not
    determine stays near its nominal value, with a standard error that says so.
    """
    views = tuple(i for i, c in enumerate(corners) if c is not None)
    if len(views) < 1:
        raise CalibrationError('the board was not found in any image of this camera')
    pts = board.points
    pixels = [np.asarray(corners[i], dtype=np.float64) for i in views]
    k = len(indices) - 1
    pnp = _pnp_poses(pixels, pts, lens)
    if _central(indices):
        rms = np.array([_pinhole_rms(lens, p, pts, u) for p, u in zip(pnp, pixels)])
        housing = FlatPortHousing.none(float(indices[0]))  # no refraction: no port to speak of
        return CameraCalibration(housing, views, tuple(pnp), rms, np.tile([0.0, 0.0, 1.0], (len(views), 1)),
                                 np.zeros((len(views), k)), None)
    axes, dists, linear_poses = [], [], list(pnp)
    for j, u in enumerate(pixels):
        rays = lens.pixel_to_ray(u)
        try:
            est = axis_planar(rays, pts[:, :2], refine=True)
            choice = choose_rotation(est.candidates, rays, pts, indices=indices)
        except CalibrationError:  # LayerError: no feasible linear solution for this view
            axes.append(np.full(3, np.nan))
            dists.append(np.full(k, np.nan))
            continue
        axes.append(est.axis)
        dists.append(choice.solution.distances)
        linear_poses[j] = BoardPose(choice.rotation, choice.solution.translation)
    axes_arr, dist_arr = np.array(axes), np.array(dists)
    feasible = np.isfinite(axes_arr).all(axis=1) & np.isfinite(dist_arr).all(axis=1)
    starts = []
    if feasible.any():
        a = axes_arr[feasible] * np.sign(axes_arr[feasible] @ axes_arr[feasible][0])[:, None]
        axis = a.mean(axis=0) / np.linalg.norm(a.mean(axis=0))
        starts.append((FlatPortHousing(normal=axis, distances=tuple(np.median(dist_arr[feasible], axis=0)),
                                       indices=tuple(indices)), linear_poses))
    if nominal_distances is not None:
        if len(nominal_distances) != k:
            raise CalibrationError(f'{len(nominal_distances)} nominal distances for a port of {k} layers '
                                   f'({len(indices)} indices)')
        starts.append((FlatPortHousing(normal=np.array([0.0, 0.0, 1.0]), distances=tuple(nominal_distances),
                                       indices=tuple(indices)), pnp))
    if fixed_layers and nominal_distances is None:
        raise CalibrationError('fixed layers need their nominal thicknesses (nominal_distances)')
    if not starts:
        raise CalibrationError('no view gave a feasible linear port estimate (a thin port seen from far, or '
                               'corner noise): give the nominal layer distances as a start')
    best, failure = None, ''
    for housing, poses in starts:
        try:
            if fixed_layers:  # a stated thickness holds whatever the start
                d = np.array(housing.distances)
                d[list(fixed_layers)] = np.asarray(nominal_distances)[list(fixed_layers)]
                housing = FlatPortHousing(normal=housing.normal, distances=tuple(d), indices=housing.indices)
            result = refine_housing(pixels, [pts] * len(pixels), lens=lens, housing=housing, poses=poses,
                                    refine_outer_index=refine_index, fixed_layers=fixed_layers,
                                    prior_distances=nominal_distances)
        except (CalibrationError, GeometryError) as exc:  # RefineError; a housing the refinement left unbuildable
            failure = str(exc)
            continue
        if best is None or result.cost < best.cost:
            best = result
    if best is None:
        raise CalibrationError(f'the non-linear refinement failed from every start: {failure}')
    return CameraCalibration(best.housing, views, best.poses, best.rms_px, axes_arr, dist_arr, best,
                             best.uncertainty)


def _opencv_distortion(lens: LensModel) -> np.ndarray:
    return np.asarray(lens.D, dtype=np.float64) if lens.model != 'equidistant' else np.zeros(5)


def _pinhole_rms(lens: LensModel, pose: BoardPose, pts: np.ndarray, u: np.ndarray) -> float:
    proj, _ = cv2.projectPoints(pts, cv2.Rodrigues(pose.rotation)[0], pose.translation, lens.K.copy(),
                                _opencv_distortion(lens).copy())
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - u) ** 2, axis=1))))


@dataclass(frozen=True)
class RigPose:
    """Camera ``c`` in camera 0: ``X_0 = R X_c + T`` (m); ``rms_px`` (2,): the reprojection
    error of the rig's own fit per camera (``'varifocal'``, ``'opencv'``), or each camera's mean
    board reprojection RMS (``'board-poses'``); ``method``: ``'board-poses'`` (the refined
    board poses of the shared views composed), ``'varifocal'`` (§5 16-point start and
    refractive refinement, with the full result in ``detail``) or ``'opencv'`` (central
    cameras, ``cv2.stereoCalibrate`` with the intrinsics fixed) or ``'board-poses+joint'``
    (then refined with both ports, ``stereo_refine``: ``rms_px`` is that fit's, and
    ``rotation_std_deg``, ``translation_std_m`` (3,) its standard errors; NaN / None otherwise)."""

    R: np.ndarray
    T: np.ndarray
    rms_px: np.ndarray
    method: str
    detail: ExtrinsicsResult | None = None
    rotation_std_deg: float = float('nan')
    translation_std_m: np.ndarray | None = None


@dataclass(frozen=True)
class RigCalibration:
    """Every camera's calibration and each further camera's pose in the first (``extrinsics``),
    with the views both saw (``shared_views``)."""

    cameras: tuple[CameraCalibration, ...]
    extrinsics: tuple[RigPose, ...]
    shared_views: tuple[tuple[int, ...], ...]


def board_distances(board: Board, n_views: int) -> list[tuple[int, int, float]]:
    """Known distances between corners of the same view in stacked correspondences: each view's
    two opposite corners of the first row and the first column (the scale of the rig)."""
    nx, ny = board.pattern
    per = nx * ny
    out = []
    for v in range(n_views):
        o = v * per
        out.append((o, o + nx - 1, (nx - 1) * board.square_m))
        out.append((o, o + (ny - 1) * nx, (ny - 1) * board.square_m))
    return out


def _opencv_stereo(board: Board, u0: list[np.ndarray], uc: list[np.ndarray], lens0: LensModel,
                   lensc: LensModel) -> RigPose:
    pts = [board.points.astype(np.float32)] * len(u0)
    size = (lens0.width, lens0.height)
    rms, *_, r_cv, t_cv, _, _ = cv2.stereoCalibrate(
        pts, [u.astype(np.float32) for u in u0], [u.astype(np.float32) for u in uc], lens0.K.copy(),
        _opencv_distortion(lens0).copy(), lensc.K.copy(), _opencv_distortion(lensc).copy(), size,
        flags=cv2.CALIB_FIX_INTRINSIC)
    R = r_cv.T  # OpenCV: X_c = R_cv X_0 + T_cv
    return RigPose(R, (-R @ t_cv).ravel(), np.array([rms, rms]), 'opencv')


def _from_board_poses(cam0: CameraCalibration, camc: CameraCalibration, both: Sequence[int]
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Camera c in camera 0 composed from each shared view's refined board poses
    (``X_0 = R_0 R_c^T (X_c - t_c) + t_0``): the chordal mean rotation and the mean translation."""
    p0 = {v: p for v, p in zip(cam0.views, cam0.poses)}
    pc = {v: p for v, p in zip(camc.views, camc.poses)}
    rots = [p0[v].rotation @ pc[v].rotation.T for v in both]
    u, _, vt = np.linalg.svd(np.sum(rots, axis=0))
    rot = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt
    t = np.mean([p0[v].translation - r @ pc[v].translation for v, r in zip(both, rots)], axis=0)
    return rot, t


def _refractive_extrinsics(cam0: CameraCalibration, camc: CameraCalibration, both: Sequence[int],
                           u0: list[np.ndarray], uc: list[np.ndarray], board: Board, lens0: LensModel,
                           lensc: LensModel, *, method: str = 'board-poses') -> RigPose:
    """Camera c in camera 0 by ``method``: ``'board-poses'`` composes the refined board poses of
    the shared views (fast, robust); ``'varifocal'`` is the varifocal paper's 16-point linear
    start refined by the refractive reprojection error with the board's scale (~35 s for a
    dozen shared board poses; its linear start is noise-sensitive on thin ports, see
    ``extrinsics``, so RANSAC picks among candidates by the refractive reprojection error)."""
    if method == 'board-poses':
        rot, t = _from_board_poses(cam0, camc, both)
        return RigPose(rot, t, np.array([float(np.mean(cam0.rms_px)), float(np.mean(camc.rms_px))]), method)
    if method != 'varifocal':
        raise CalibrationError(f"extrinsics method must be 'board-poses' or 'varifocal', got {method!r}")
    a, b = np.concatenate(u0), np.concatenate(uc)
    res = calibrate_extrinsics(a, b, lens0, lensc, cam0.housing, camc.housing,
                               known_distances=board_distances(board, len(both)))
    return RigPose(res.R, res.T, res.rms_px, method, res)


def calibrate_rig(corners: Sequence[Sequence[np.ndarray | None]], board: Board, lenses: Sequence[LensModel],
                  indices: Sequence[Sequence[float]], *,
                  nominal_distances: Sequence[Sequence[float] | None] | None = None,
                  refine_index: bool = False, fixed_layers: Sequence[int] = (),
                  extrinsics: str = 'board-poses') -> RigCalibration:
    """``corners[view][camera]`` -> each camera's port, and cameras 1.. in camera 0 (module docstring)."""
    n_cams = len(lenses)
    corners = [align_orders(list(v)) for v in corners]  # the same corner labelled alike in every camera
    nominal = list(nominal_distances) if nominal_distances is not None else [None] * n_cams
    cams = tuple(calibrate_camera([v[c] for v in corners], board, lenses[c], indices[c],
                                  nominal_distances=nominal[c], refine_index=refine_index,
                                  fixed_layers=fixed_layers) for c in range(n_cams))
    poses: list[RigPose] = []
    shared = []
    for c in range(1, n_cams):
        both = tuple(i for i, v in enumerate(corners) if v[0] is not None and v[c] is not None)
        if len(both) < 1:
            raise CalibrationError(f'no board pose was seen by both camera 0 and camera {c}: '
                                   'the rig extrinsics need at least one')
        u0 = [np.asarray(corners[i][0], float) for i in both]
        uc = [np.asarray(corners[i][c], float) for i in both]
        if _central(indices[0]) and _central(indices[c]):
            poses.append(_opencv_stereo(board, u0, uc, lenses[0], lenses[c]))
        else:
            poses.append(_refractive_extrinsics(cams[0], cams[c], both, u0, uc, board, lenses[0], lenses[c],
                                                method=extrinsics))
        shared.append(both)
    if n_cams == 2 and extrinsics == 'board-poses' and not (_central(indices[0]) and _central(indices[1])):
        cams, joint = _joint(cams, corners, board, lenses, poses[0], fixed_layers, refine_index, nominal)
        poses = [joint]
    return RigCalibration(cams, tuple(poses), tuple(shared))


def _joint(cams: tuple[CameraCalibration, ...], corners: Sequence[Sequence[np.ndarray | None]], board: Board,
           lenses: Sequence[LensModel], start: RigPose, fixed_layers: Sequence[int], refine_index: bool,
           nominal: Sequence[Sequence[float] | None]) -> tuple[tuple[CameraCalibration, ...], RigPose]:
    """Both ports, the rig and the board poses refined together (``stereo_refine``): a board
    pose seen by both cameras is one pose, which pins the baseline; a pose only one camera saw
    (e.g. close to its port, filling its view) still constrains that camera's port."""
    first = dict(zip(cams[0].views, cams[0].poses))
    second = dict(zip(cams[1].views, cams[1].poses))
    views = sorted(set(first) | set(second))
    starts = [first[v] if v in first else
              BoardPose(start.R @ second[v].rotation, start.R @ second[v].translation + start.T) for v in views]
    res = refine_stereo([(corners[v][0], corners[v][1]) for v in views], board.points,
                        lenses=(lenses[0], lenses[1]), housings=(cams[0].housing, cams[1].housing),
                        R=start.R, T=start.T, poses=starts, fixed_layers=fixed_layers,
                        refine_index=refine_index, prior_distances=(nominal[0], nominal[1]))
    updated = []
    for c, cam in enumerate(cams[:2]):
        idx = [j for j, v in enumerate(views) if corners[v][c] is not None]
        poses = [res.poses[j] for j in idx]
        if c == 1:  # board -> camera 1 from board -> camera 0 and camera 1 in camera 0
            poses = [BoardPose(res.R.T @ p.rotation, res.R.T @ (p.translation - res.T)) for p in poses]
        updated.append(replace(cam, housing=res.housings[c], views=tuple(views[j] for j in idx), poses=tuple(poses),
                               rms_px=res.view_rms_px[c, idx], uncertainty=res.port_uncertainties[c]))
    return tuple(updated), RigPose(res.R, res.T, res.rms_px, 'board-poses+joint',
                                   rotation_std_deg=res.rotation_std_deg, translation_std_m=res.translation_std_m)
