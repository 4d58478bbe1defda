"""Refractive calibration accuracy: the papers' trends on simulated correspondences, and end to
end on the simulator's checkerboard bag.

Agrawal Fig. 2's setting (§3.2: 45 deg field of view over 1000 px, Case 2 with d_0 = 300 and
d_1 = 450 units, mu_1 = 1.5, the axis anywhere in a 45 deg cone, 100 points between d_0 and
2 d_0 beyond the port, RANSAC with 200 samples): port axis error of the 11-point and the
8-point methods (the paper: the 8-point one is better), and the glass thickness d_1 by §4 from
the 8-point axis (Fig. 4; d_0 leaves no trace in Case 2).

Our pool rig's port (exact correspondences from ``FlatPortHousing.backproject``, pixel noise added; 30
trials per noise level, pinhole 500 px, port tilted 3 deg, 5 mm air gap + 8 mm acrylic,
targets 0.5-1.5 m away):
* port axis error of the 11-point and the 8-point methods inside RANSAC on a 3D target (on
  this thin port seen from far the 8-point one is not better: its advantage needs the strong
  refraction of Fig. 2's setting), and of the planar-board method (§6.1);
* layer thickness error of the linear §4 step given the 8-point axis;
* the central approximation: a pinhole pose (OpenCV PnP, refraction ignored) of the same board
  views, its t_z error against the refractive truth (Agrawal Fig. 7's point);
* rig extrinsics by the varifocal 16-point linear method (rotation / translation error,
  varifocal Fig. 9), with the rotation as §5 prints it and, with the translation's direction,
  from the ``[T]x R`` block. As printed, R from E_v's own R entries collapses at 0.1 px here
  and also in a setting like the paper's (35 mm ports, cameras 45 deg apart, 16 points: ~90
  deg at 0.1 px, measured while writing this); the block's errors grow smoothly with noise.
  ``|T|`` is weakly observable from correspondences alone: the board's square fixes it.
End to end (``bags/checkerboard``: 12 poses ~0.9 m away seen by both cameras and 12 close to
each port filling its view, still water, corners detected by OpenCV): port normal error, air
gap error and its standard error (with the far poses only too: they do not determine it),
water index, extrinsics rotation and baseline errors (the default rig method, and the
varifocal one), mean reprojection error of the ``calibrate`` pipeline: nominal 4 mm air gap
start and prior (truth 5 mm), the 8 mm glass held at its stated thickness (in Case 3 it trades
off against the air gap: its standard error if free is printed), the water index refined with the port (§6.2's closed
form is for Case 1), the rig from the refined board poses and the joint refinement.

Run: python bench/calibration_accuracy.py   (writes bench/out/calibration_accuracy.png)
"""
from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

from wavy_triangulation.calibration.axis import axis_planar, ransac_axis  # noqa: E402
from wavy_triangulation.calibration.board import Board  # noqa: E402
from wavy_triangulation.calibration.board_views import board_views  # noqa: E402
from wavy_triangulation.calibration.extrinsics import linear_extrinsics_16pt  # noqa: E402
from wavy_triangulation.calibration.layers import solve_layers  # noqa: E402
from wavy_triangulation.calibration.rig_calibration import calibrate_camera, calibrate_rig  # noqa: E402
from wavy_triangulation.errors import WavyError  # noqa: E402
from wavy_triangulation.geometry import FlatPortHousing, LensModel  # noqa: E402
from wavy_triangulation.geometry.agrawal_afp import afp_project  # noqa: E402
from wavy_triangulation.rig import rotation_from_rpy  # noqa: E402
from wavy_triangulation.sim.scenario import load_scenario  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
OUT = REPO / 'bench' / 'out'
LENS = LensModel.pinhole(fx=500.0, fy=500.0, cx=320.0, cy=240.0, width=640, height=480)
TILT = rotation_from_rpy(np.radians([3.0, -2.0, 0.0])) @ np.array([0.0, 0.0, 1.0])
HOUSING = FlatPortHousing(normal=TILT, distances=(0.005, 0.008), indices=(1.0, 1.49, 1.333))
NOISE = (0.0, 0.1, 0.25, 0.5, 1.0)
TRIALS = 30
PAPER_F = 500.0 / np.tan(np.radians(22.5))  # 45 deg over 1000 px
PAPER_LENS = LensModel.pinhole(fx=PAPER_F, fy=PAPER_F, cx=500.0, cy=500.0, width=1000, height=1000)
FAR_POSES = 12  # bags/checkerboard frames 0-11: ~0.9 m away, both cameras


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip(abs(a @ b) / np.linalg.norm(a) / np.linalg.norm(b), -1.0, 1.0))))


def _views(rng: np.random.Generator, n: int, planar: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Exact pixels (n, 2), target points (n, 3) in the target frame, and the pose (R, t)."""
    px = np.column_stack([rng.uniform(40, 600, n), rng.uniform(40, 440, n)])
    o, d, _ = HOUSING.backproject(LENS.pixel_to_ray(px))
    rot = rotation_from_rpy(rng.uniform(-0.3, 0.3, 3))
    t = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.1, 0.1), rng.uniform(0.7, 1.2)])
    if planar:  # the board plane z = 0 of the target frame, posed by (rot, t)
        normal = rot[:, 2]
        lam = ((t - o) @ normal) / (d @ normal)
    else:
        lam = rng.uniform(0.5, 1.5, n)
    x_cam = o + lam[:, None] * d
    return px, (x_cam - t) @ rot, rot, t


def _paper_view(rng: np.random.Generator, n: int = 100) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Agrawal §3.2's simulation: pixels (n, 2), target points (n, 3) and the true axis."""
    theta, phi = np.radians(45.0) * np.sqrt(rng.uniform()), rng.uniform(0.0, 2.0 * np.pi)
    axis = np.array([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)])
    housing = FlatPortHousing(normal=axis, distances=(0.3, 0.45), indices=(1.0, 1.5, 1.0))
    px = rng.uniform(0.0, 1000.0, (4 * n, 2))
    o, d, ok = housing.backproject(PAPER_LENS.pixel_to_ray(px))
    px, o, d = px[ok][:n], o[ok][:n], d[ok][:n]
    lam = (housing.total_thickness + rng.uniform(0.3, 0.6, len(px)) - o @ axis) / (d @ axis)
    rot = rotation_from_rpy(rng.uniform(-np.pi, np.pi, 3))
    return px, (o + lam[:, None] * d - rng.normal(0.0, 0.3, 3)) @ rot, axis


def paper_setting() -> dict[str, np.ndarray]:
    """Axis error (deg, median over trials) of the 11- and 8-point methods in RANSAC, Fig. 2's setting."""
    rng = np.random.default_rng(1)
    out = {'paper_axis_11': np.zeros(len(NOISE)), 'paper_axis_8': np.zeros(len(NOISE)),
           'paper_thickness': np.zeros(len(NOISE))}
    for i, sigma in enumerate(NOISE):
        acc: dict[str, list[float]] = {k: [] for k in out}
        for _ in range(TRIALS):
            px, pts, axis = _paper_view(rng)
            rays = PAPER_LENS.pixel_to_ray(px + rng.normal(0.0, sigma, px.shape))
            for name, method in (('paper_axis_11', '11point'), ('paper_axis_8', '8point')):
                try:
                    est = ransac_axis(rays, pts, method=method, threshold=max(3.0 * sigma, 0.05) / PAPER_F,
                                      iterations=200, rng=0)
                    acc[name].append(_angle(est.axis, axis))
                    if name == 'paper_axis_8':  # Fig. 4: d_1 by §4 from the 8-point axis (d_0 unobservable)
                        sol = solve_layers(rays, pts, axis=est.axis, rotation=est.rotation, t_perp=est.t_perp,
                                           indices=(1.0, 1.5, 1.0), check=False)
                        acc['paper_thickness'].append(abs(float(sol.distances[1]) / 0.45 - 1.0))
                except (ValueError, WavyError):  # CalibrationError, GeometryError; numpy's own
                    acc[name].append(np.nan)
        for k in out:
            out[k][i] = float(np.nanmedian(acc[k])) if np.isfinite(acc[k]).any() else np.nan
    return out


def simulated() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    out = {k: np.zeros(len(NOISE)) for k in ('axis_11', 'axis_8', 'axis_planar', 'thickness', 'pinhole_tz',
                                              'refractive_tz', 'ext_rot', 'ext_t', 'ext_rot_essential',
                                              'ext_t_direction_essential')}
    for i, sigma in enumerate(NOISE):
        acc = {k: [] for k in out}
        for _ in range(TRIALS):
            px, pts, rot, t = _views(rng, 60, planar=False)
            rays = LENS.pixel_to_ray(px + rng.normal(0.0, sigma, px.shape))
            for name, method in (('axis_11', '11point'), ('axis_8', '8point')):
                try:  # inside RANSAC, as the paper's §3.2 simulations (3 sigma inlier bound)
                    est = ransac_axis(rays, pts, method=method, threshold=max(3.0 * sigma, 0.05) / 500.0,
                                      iterations=40, rng=0)
                    acc[name].append(_angle(est.axis, HOUSING.normal))
                    if name == 'axis_8':
                        sol = solve_layers(rays, pts, axis=est.axis, rotation=est.rotation, t_perp=est.t_perp,
                                           indices=HOUSING.indices, check=False)
                        acc['thickness'].append(float(np.max(np.abs(sol.distances / HOUSING.distances - 1.0))))
                        acc['refractive_tz'].append(abs(float(sol.translation[2] - t[2])))
                except (ValueError, WavyError):  # CalibrationError, GeometryError; numpy's own
                    acc[name].append(np.nan)
            bpx, bpts, brot, bt = _views(rng, 60, planar=True)
            noisy = bpx + rng.normal(0.0, sigma, bpx.shape)
            try:
                acc['axis_planar'].append(_angle(axis_planar(LENS.pixel_to_ray(noisy), bpts[:, :2]).axis,
                                                 HOUSING.normal))
            except (ValueError, WavyError):  # CalibrationError, GeometryError; numpy's own
                acc['axis_planar'].append(np.nan)
            ok, _, tvec = cv2.solvePnP(bpts, noisy, LENS.K.copy(), np.zeros(5))
            acc['pinhole_tz'].append(abs(float(tvec[2, 0]) - bt[2]) if ok else np.nan)
            # two cameras 27.5 cm apart see the same (non-coplanar: one plane is degenerate) points
            x_cam = pts @ rot.T + t
            noisy_3d = px + rng.normal(0.0, sigma, px.shape)
            r2 = rotation_from_rpy(np.radians([1.0, -2.0, 0.5]))
            t2 = np.array([0.275, 0.01, -0.005])  # camera 2 in camera 1: X_1 = R X_2 + T
            x2 = (x_cam - t2) @ r2
            ray2, ok2 = afp_project(HOUSING, x2)
            px2 = LENS.normalized_to_pixel(ray2[:, :2] / ray2[:, 2:3])
            keep = ok2 & (px2[:, 0] > 0) & (px2[:, 0] < 640) & (px2[:, 1] > 0) & (px2[:, 1] < 480)
            try:
                R, T = linear_extrinsics_16pt(LENS.pixel_to_ray(noisy_3d[keep]),
                                              LENS.pixel_to_ray(px2[keep] + rng.normal(0.0, sigma, px2[keep].shape)),
                                              HOUSING, HOUSING)
                acc['ext_rot'].append(float(np.degrees(np.arccos(np.clip((np.trace(R.T @ r2) - 1) / 2, -1, 1)))))
                acc['ext_t'].append(float(np.linalg.norm(T - t2) / np.linalg.norm(t2)))
                R_e, T_e = linear_extrinsics_16pt(LENS.pixel_to_ray(noisy_3d[keep]),
                                                LENS.pixel_to_ray(px2[keep] + rng.normal(0.0, sigma, px2[keep].shape)),
                                                HOUSING, HOUSING, rotation='essential')
                acc['ext_rot_essential'].append(
                    float(np.degrees(np.arccos(np.clip((np.trace(R_e.T @ r2) - 1) / 2, -1, 1)))))
                acc['ext_t_direction_essential'].append(
                    float(np.degrees(np.arccos(np.clip(T_e @ t2 / np.linalg.norm(T_e) / np.linalg.norm(t2), -1, 1)))))
            except (ValueError, WavyError):  # CalibrationError, GeometryError; numpy's own
                acc['ext_rot'].append(np.nan)
                acc['ext_t'].append(np.nan)
                acc['ext_rot_essential'].append(np.nan)
                acc['ext_t_direction_essential'].append(np.nan)
        for k in out:
            out[k][i] = float(np.nanmedian(acc[k])) if np.isfinite(acc[k]).any() else np.nan
    return out


def end_to_end() -> dict[str, float]:
    sc = load_scenario('checkerboard')
    board = Board.parse('10x8', 0.03)
    topics = [('/stereo/left/image_raw', '/stereo/left/image_raw/compressed'),
              ('/stereo/right/image_raw', '/stereo/right/image_raw/compressed')]
    views = board_views(REPO / 'bags' / 'checkerboard', topics, board, progress=False)
    lenses = [cam.lens for cam in sc.cameras]
    # the glass at its stated 8 mm (it trades off against the air gap, Agrawal §7), the water
    # index estimated; the air gap started from (and weakly held to) a nominal 4 mm (truth 5 mm)
    nominal = (0.004, 0.008)
    rig = calibrate_rig([v.corners for v in views], board, lenses, [cam.housing.indices for cam in sc.cameras],
                        nominal_distances=[nominal] * 2, fixed_layers=(1,), refine_index=True)
    m: dict[str, float] = {}
    for c, (cal, cam) in enumerate(zip(rig.cameras, sc.cameras)):
        m[f'cam{c}_normal_error_deg'] = _angle(cal.housing.normal, cam.housing.normal)
        m[f'cam{c}_normal_std_deg'] = cal.uncertainty.axis_deg
        rel = np.abs(np.array(cal.housing.distances) / np.array(cam.housing.distances) - 1.0)
        m[f'cam{c}_thickness_error_max'] = float(rel[0])  # the air gap; the glass is held at its stated value
        m[f'cam{c}_air_gap_std_rel'] = float(cal.uncertainty.distances_rel[0])
        # the far poses alone (what the bag held before the close ones): the air gap is not determined
        far = calibrate_camera([v.corners[c] for v in views[:FAR_POSES]], board, lenses[c], cam.housing.indices,
                               nominal_distances=nominal, fixed_layers=(1,), refine_index=True)
        m[f'cam{c}_air_gap_std_rel_far_poses_only'] = float(far.uncertainty.distances_rel[0])
        m[f'cam{c}_air_gap_error_rel_far_poses_only'] = abs(far.housing.distances[0] / cam.housing.distances[0] - 1)
        m[f'cam{c}_water_index_error_rel'] = abs(cal.housing.indices[-1] / cam.housing.indices[-1] - 1.0)
        m[f'cam{c}_reprojection_px_mean'] = float(np.mean(cal.rms_px))
    # why the glass is held: free, next to water, it and the air gap trade off (Agrawal §7)
    free = calibrate_camera([v.corners[0] for v in views], board, lenses[0], sc.cameras[0].housing.indices,
                            nominal_distances=nominal, refine_index=True)
    m['cam0_glass_std_rel_if_free'] = float(free.uncertainty.distances_rel[1])
    m['cam0_air_gap_std_rel_if_glass_free'] = float(free.uncertainty.distances_rel[0])
    # truth: camera 1 in camera 0 from the rig poses (R_rig_cam, t_rig_cam)
    c0, c1 = sc.cameras
    r_true = c0.R_rig_cam.T @ c1.R_rig_cam
    t_true = c0.R_rig_cam.T @ (c1.t_rig_cam - c0.t_rig_cam)
    pose = rig.extrinsics[0]
    m['extrinsics_rotation_error_deg'] = float(np.degrees(np.arccos(np.clip((np.trace(pose.R.T @ r_true) - 1) / 2,
                                                                            -1.0, 1.0))))
    m['extrinsics_translation_error_rel'] = float(np.linalg.norm(pose.T - t_true) / np.linalg.norm(t_true))
    m['reprojection_px_mean'] = float(np.mean([m['cam0_reprojection_px_mean'], m['cam1_reprojection_px_mean']]))
    # the rig by the varifocal paper's §5 instead: 16-point linear start, refractive refinement
    vf = calibrate_rig([v.corners for v in views], board, lenses, [cam.housing.indices for cam in sc.cameras],
                       nominal_distances=[nominal] * 2, fixed_layers=(1,), refine_index=True,
                       extrinsics='varifocal').extrinsics[0]
    m['varifocal_rotation_error_deg'] = float(np.degrees(np.arccos(np.clip((np.trace(vf.R.T @ r_true) - 1) / 2,
                                                                           -1.0, 1.0))))
    m['varifocal_translation_error_rel'] = float(np.linalg.norm(vf.T - t_true) / np.linalg.norm(t_true))
    m['water_index_error_rel'] = max(m['cam0_water_index_error_rel'], m['cam1_water_index_error_rel'])
    return m


def _plot(sim: dict[str, np.ndarray]) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8))
    for k, label in (('paper_axis_11', '11-point, Fig. 2 setting'), ('paper_axis_8', '8-point, Fig. 2 setting'),
                     ('axis_11', '11-point, our port'), ('axis_8', '8-point, our port'),
                     ('axis_planar', 'planar (§6.1), our port')):
        ax[0].plot(NOISE, sim[k], 'o--' if k.startswith('paper') else 'o-', label=label)
    ax[0].set(xlabel='pixel noise σ (px)', ylabel='axis error (deg)', title='port axis (Agrawal Fig. 2/4)')
    ax[1].plot(NOISE, 1e3 * sim['pinhole_tz'], 'o-', label='pinhole pose (central approx.)')
    ax[1].plot(NOISE, 1e3 * sim['refractive_tz'], 'o-', label='refractive (§4)')
    ax[1].set(xlabel='pixel noise σ (px)', ylabel='|t_z error| (mm)', yscale='log', title='board distance')
    ax[2].plot(NOISE, sim['ext_rot'], 'o-', label='rotation (deg), §5 as printed')
    ax[2].plot(NOISE, sim['ext_rot_essential'], 'o-', label='rotation (deg), from the [T]xR block')
    ax[2].plot(NOISE, 100 * sim['ext_t'], 'o-', label='translation (% of baseline), §5 as printed')
    ax[2].plot(NOISE, sim['ext_t_direction_essential'], 'o-', label='translation direction (deg), [T]xR block')
    ax[2].set(xlabel='pixel noise σ (px)', title='rig extrinsics, varifocal 16-point (Fig. 9)')
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    OUT.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT / 'calibration_accuracy.png', dpi=110)


def main() -> None:
    sim = {**paper_setting(), **simulated()}
    _plot(sim)
    metrics: dict[str, float] = {}
    for k, v in sim.items():
        for sigma, x in zip(NOISE, v):
            metrics[f'sim_{k}_at_{sigma:g}px'] = float(x)
    e2e = end_to_end()
    metrics.update(e2e)
    i = NOISE.index(0.5)
    metrics['thin_port_eight_over_eleven_point_at_0.5px'] = float(sim['axis_8'][i] / sim['axis_11'][i])
    for k, v in metrics.items():
        print(f'{k}: {v:.4g}')
    emit('calibration_accuracy', metrics, {
        'eight_point_over_eleven_point_axis_error_at_0.5px': (sim['paper_axis_8'][i] / sim['paper_axis_11'][i],
                                                              '<=', 1.0),
        'normal_error_deg': (max(e2e['cam0_normal_error_deg'], e2e['cam1_normal_error_deg']), '<=', 0.5),
        'thickness_error_rel': (max(e2e['cam0_thickness_error_max'], e2e['cam1_thickness_error_max']), '<=', 0.05),
        'water_index_error_rel': (e2e['water_index_error_rel'], '<=', 0.02),
        'extrinsics_rotation_error_deg': (e2e['extrinsics_rotation_error_deg'], '<=', 0.5),
        'extrinsics_translation_error_rel': (e2e['extrinsics_translation_error_rel'], '<=', 0.01),
        'reprojection_px_mean': (e2e['reprojection_px_mean'], '<=', 0.5),
        'varifocal_extrinsics_rotation_error_deg': (e2e['varifocal_rotation_error_deg'], '<=', 0.5),
        'varifocal_extrinsics_translation_error_rel': (e2e['varifocal_translation_error_rel'], '<=', 0.01)})


if __name__ == '__main__':
    main()
