"""Forward projection benchmark: three ways through a flat port, and x_flat(X).

1e5 random points in water (air gap -> acrylic -> water, Agrawal's Case 3, port
tilted 3 degrees) are projected to pixels by
  a. Agrawal's analytical forward projection (degree-12 polynomial),
  b. the pixel-wise varifocal model (table + recurrence + Newton on E(r_w)),
  c. generic Gauss-Newton on the pixel through back-projection,
timed in one run; the truth is the pixel each point was traced from. Then
x_flat(X) of a pool-like rig (15 cm deep, camera tilted 10 degrees, housing
tilted 2 degrees, plumb_bob lens) on 1e5 airborne points, in points/s on one
core (numpy's elementwise kernels are single-threaded).

Run: python bench/forward_projection.py
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import best_time, emit  # noqa: E402

from wavy_triangulation.geometry import FlatInterface, FlatPortHousing, LensModel, RefractiveCamera  # noqa: E402
from wavy_triangulation.geometry.agrawal_afp import afp_project  # noqa: E402
from wavy_triangulation.geometry.housing_newton import newton_project  # noqa: E402
from wavy_triangulation.geometry.varifocal import VarifocalTable, varifocal_project  # noqa: E402

N_POINTS = 100_000
TOL_PX = 1e-3


def _tilted(angle_deg: float, azimuth_deg: float) -> np.ndarray:
    a, b = np.radians(angle_deg), np.radians(azimuth_deg)
    return np.array([np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)])


def _rot_x(angle_deg: float) -> np.ndarray:
    c, s = np.cos(np.radians(angle_deg)), np.sin(np.radians(angle_deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _pixels(lens: LensModel, rays: np.ndarray) -> np.ndarray:
    return lens.normalized_to_pixel(rays[..., :2] / rays[..., 2:3])


def housing_methods(rng: np.random.Generator) -> dict[str, float]:
    lens = LensModel.pinhole(fx=800.0, fy=800.0, cx=320.0, cy=240.0, width=640, height=480)
    housing = FlatPortHousing(normal=_tilted(3.0, 40.0), distances=(0.005, 0.008), indices=(1.0, 1.49, 1.333))
    truth = rng.uniform([0.0, 0.0], [640.0, 480.0], size=(N_POINTS, 2))
    origins, dirs, _ = housing.backproject(lens.pixel_to_ray(truth))
    points = origins + rng.uniform(0.05, 3.0, size=(N_POINTS, 1)) * dirs

    out: dict[str, float] = {}
    afp = {}
    t_afp = best_time(lambda: afp.setdefault('r', afp_project(housing, points)), repeats=1)
    err_afp = np.linalg.norm(_pixels(lens, afp['r'][0]) - truth, axis=-1)

    table = VarifocalTable(housing)
    iters_needed = None
    for iters in range(1, 10):
        rays, _, _ = varifocal_project(table, points, newton_iterations=iters)
        if np.nanmax(np.linalg.norm(_pixels(lens, rays) - truth, axis=-1)) < TOL_PX:
            iters_needed = iters
            break
    if iters_needed is None:
        raise SystemExit('varifocal Newton did not reach 1e-3 px in 9 iterations')
    # the paper's Fig. 8 in numbers: recurrence alone converges linearly, Newton quadratically
    for k in range(0, 4):
        rays, _, _ = varifocal_project(table, points, recurrence_steps=1, newton_iterations=k)
        out[f'varifocal_1rec_newton{k}_max_err_px'] = float(np.nanmax(np.linalg.norm(_pixels(lens, rays) - truth,
                                                                                      axis=-1)))
    for k in (1, 3, 10, 30):
        rays, _, _ = varifocal_project(table, points, recurrence_steps=k, newton_iterations=0)
        out[f'varifocal_recurrence{k}_max_err_px'] = float(np.nanmax(np.linalg.norm(_pixels(lens, rays) - truth,
                                                                                    axis=-1)))
    vf = {}
    t_vf = best_time(lambda: vf.__setitem__(
        'r', varifocal_project(table, points, newton_iterations=iters_needed)), repeats=5)
    err_vf = np.linalg.norm(_pixels(lens, vf['r'][0]) - truth, axis=-1)
    t_table = best_time(lambda: VarifocalTable(housing), repeats=3)

    nw = {}
    t_nw = best_time(lambda: nw.setdefault('r', newton_project(housing, points)), repeats=1)
    err_nw = np.linalg.norm(_pixels(lens, nw['r'][0]) - truth, axis=-1)
    agree = max(np.nanmax(np.linalg.norm(_pixels(lens, a) - _pixels(lens, b), axis=-1))
                for a, b in ((afp['r'][0], nw['r'][0]), (afp['r'][0], vf['r'][0])))

    out.update({
        'afp12_us_per_point': t_afp / N_POINTS * 1e6,
        'varifocal_us_per_point': t_vf / N_POINTS * 1e6,
        'newton_us_per_point': t_nw / N_POINTS * 1e6,
        'varifocal_table_build_ms': t_table * 1e3,
        'afp12_max_err_px': float(np.nanmax(err_afp)),
        'varifocal_max_err_px': float(np.nanmax(err_vf)),
        'newton_max_err_px': float(np.nanmax(err_nw)),
        'varifocal_newton_iters_for_1e-3px': float(iters_needed),
        'afp12_valid_fraction': float(np.mean(afp['r'][1])),
        'max_disagreement_px': float(agree),
        'varifocal_speedup_vs_afp12': t_afp / t_vf,
        'newton_speedup_vs_afp12': t_afp / t_nw,
    })
    return out


def x_flat_speed(rng: np.random.Generator) -> dict[str, float]:
    lens = LensModel(K=np.array([[800.0, 0.0, 320.0], [0.0, 800.0, 240.0], [0.0, 0.0, 1.0]]),
                     D=np.array([-0.12, 0.05, 1e-4, -2e-4, 0.0]), model='plumb_bob', width=640, height=480)
    camera = RefractiveCamera(
        lens=lens,
        housing=FlatPortHousing(normal=_tilted(2.0, 120.0), distances=(0.005, 0.008), indices=(1.0, 1.49, 1.333)),
        R_rig_cam=_rot_x(10.0), t_rig_cam=np.array([0.1375, 0.0, 0.0]),
        interface=FlatInterface.water_surface(height=0.15))
    truth = rng.uniform([0.0, 0.0], [640.0, 480.0], size=(N_POINTS, 2))
    rays = camera.backproject(truth)
    points = rays.point_at_height(rng.uniform(0.8, 2.0, size=N_POINTS), camera.interface.normal)
    res = {}
    t = best_time(lambda: res.__setitem__('p', camera.project(points)), repeats=7)
    err = np.linalg.norm(res['p'].pixels - truth, axis=-1)
    t_jac = best_time(lambda: camera.project(points, jacobian=True), repeats=3)
    return {
        'x_flat_points_per_s': N_POINTS / t,
        'x_flat_with_jacobian_points_per_s': N_POINTS / t_jac,
        'x_flat_max_err_px': float(np.nanmax(err)),
        'x_flat_valid_fraction': float(np.mean(res['p'].valid & rays.valid)),
    }


def main() -> None:
    rng = np.random.default_rng(20261213)
    metrics = housing_methods(rng)
    metrics.update(x_flat_speed(rng))
    for key, value in metrics.items():
        print(f'{key:40s} {value:.6g}')
    emit('forward_projection', metrics, {
        'varifocal_speedup_vs_afp12': (metrics['varifocal_speedup_vs_afp12'], '>=', 10.0),
        'varifocal_max_err_px': (metrics['varifocal_max_err_px'], '<=', TOL_PX),
        'x_flat_points_per_s': (metrics['x_flat_points_per_s'], '>=', 2_000_000.0),
    })


if __name__ == '__main__':
    main()
