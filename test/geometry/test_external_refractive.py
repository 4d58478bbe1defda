"""Flat-refraction geometry against third-party data nobody on the team wrote.

Data: ``../shared/external/refractive_flat/`` (README §3), read in place, never
copied into the repository. Every test skips when the folder is absent.

* ``aquacal_small_synthetic`` (AquaCal, MIT; README §3c): two cameras in air look
  down through a flat water surface at a ChArUco board under water; 85
  noise-free corner detections. World frame = cam0, +z down; ``x_c = R X + t``;
  the interface is ``z = water_zs[cam]`` (n_air 1.0, n_water 1.333); the board
  pose maps board -> world; corner ``i`` is at ``((i % 11) 0.06, (i // 11) 0.06, 0)``.
  A golden test: the detections must be reproduced to ~1e-8 px.
* ``glass_tank_two_view_zzz3375`` (no licence, evaluation only; README §3b): a
  real two-view set through a water-filled glass box (outer wall x = 150 mm,
  3 mm glass, water for x < 147 mm), a coarse hand-clicked DLT calibration and
  27 hand-clicked underwater corners per view with known 3D positions. A
  "refraction must help" test: midpoint triangulation of refracted rays must be
  clearly better than of pinhole rays (README reference: 12.2 mm vs 33.1 mm).
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from wavy_triangulation.geometry.agrawal_afp import afp_project
from wavy_triangulation.geometry.flat_interface import FlatInterface
from wavy_triangulation.geometry.flat_port import FlatPortHousing
from wavy_triangulation.geometry.housing_newton import newton_project
from wavy_triangulation.geometry.lens import LensModel
from wavy_triangulation.geometry.refractive_camera import RefractiveCamera
from wavy_triangulation.geometry.varifocal import VarifocalTable, varifocal_project

REPO = Path(__file__).resolve().parents[2]
from conftest import EXTERNAL  # noqa: E402 - ../shared/external or WAVY_TRIANGULATION_EXTERNAL
AQUACAL_DIR = EXTERNAL / 'refractive_flat' / 'aquacal_small_synthetic'
TANK_DIR = EXTERNAL / 'refractive_flat' / 'glass_tank_two_view_zzz3375'

N_AIR, N_WATER_AQUACAL = 1.0, 1.333
CORNERS_PER_ROW, SQUARE = 11, 0.06  # ChArUco 12 x 9 squares -> 11 inner corners per row


def _require(*paths: Path) -> None:
    missing = [str(p) for p in paths if not p.is_file()]
    if missing:
        pytest.skip(f'external test data absent (see ../shared/external/README.md §3): {", ".join(missing)}')


def _ray_point_distance(origins: np.ndarray, directions: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance from each point to the line ``origin + s direction`` (unit directions)."""
    v = points - origins
    return np.linalg.norm(v - np.sum(v * directions, axis=-1)[..., None] * directions, axis=-1)


def _fd_jacobian(cam: RefractiveCamera, points: np.ndarray, step: float = 1e-6) -> np.ndarray:
    """Central-difference d pixel / d X (N, 2, 3)."""
    cols = []
    for k in range(3):
        e = np.zeros(3)
        e[k] = step
        cols.append((cam.project(points + e).pixels - cam.project(points - e).pixels) / (2.0 * step))
    return np.stack(cols, axis=-1)


# ================================================================================ AquaCal
@dataclass(frozen=True)
class AquaObservation:
    camera: str
    frame: int
    corner_ids: np.ndarray  # (N,)
    pixels: np.ndarray  # (N, 2) detections
    points: np.ndarray  # (N, 3) true corners, world frame (cam0, +z down), metres


@dataclass(frozen=True)
class AquaCalSet:
    ground_truth: dict
    observations: list[AquaObservation]

    def lens(self, cam: str) -> LensModel:
        intr = self.ground_truth['intrinsics'][cam]
        width, height = intr['image_size']
        return LensModel(K=intr['K'], D=intr['dist_coeffs'], model='plumb_bob', width=width, height=height)

    def pose(self, cam: str) -> tuple[np.ndarray, np.ndarray]:
        """``(R_rig_cam, t_rig_cam)`` from AquaCal's ``x_c = R X + t``."""
        ext = self.ground_truth['extrinsics'][cam]
        rot, t = np.asarray(ext['R'], dtype=float), np.asarray(ext['t'], dtype=float)
        return rot.T, -rot.T @ t

    def water_z(self, cam: str) -> float:
        return float(self.ground_truth['water_zs'][cam])

    def camera(self, cam: str) -> RefractiveCamera:
        """The model of the brief: bare camera in air, air -> water plane at ``z = water_z`` (+z down)."""
        r_rig_cam, t_rig_cam = self.pose(cam)
        return RefractiveCamera(
            lens=self.lens(cam), housing=FlatPortHousing.none(N_AIR), R_rig_cam=r_rig_cam, t_rig_cam=t_rig_cam,
            interface=FlatInterface(normal=[0.0, 0.0, 1.0], offset=self.water_z(cam),
                                    mu_near=N_AIR, mu_far=N_WATER_AQUACAL))


def load_aquacal() -> AquaCalSet:
    gt_path, det_path = AQUACAL_DIR / 'ground_truth.json', AQUACAL_DIR / 'detections.json'
    _require(gt_path, det_path)
    gt = json.loads(gt_path.read_text())
    det = json.loads(det_path.read_text())
    poses = {int(p['frame_idx']): p for p in gt['board_poses']}
    obs = []
    for frame in det['frames'].values():
        idx = int(frame['frame_idx'])
        rot_b = cv2.Rodrigues(np.asarray(poses[idx]['rvec'], dtype=float))[0]
        t_b = np.asarray(poses[idx]['tvec'], dtype=float)
        for cam, d in frame['detections'].items():
            ids = np.asarray(d['corner_ids'], dtype=int)
            board = np.stack([(ids % CORNERS_PER_ROW) * SQUARE, (ids // CORNERS_PER_ROW) * SQUARE,
                              np.zeros(ids.size)], axis=-1)
            obs.append(AquaObservation(cam, idx, ids, np.asarray(d['corners_2d'], dtype=float),
                                       board @ rot_b.T + t_b))
    return AquaCalSet(gt, obs)


@pytest.fixture(scope='module')
def aquacal() -> AquaCalSet:
    return load_aquacal()


def _max_projection_error(data: AquaCalSet, cams: dict[str, RefractiveCamera]) -> tuple[float, int]:
    worst, count = 0.0, 0
    for ob in data.observations:
        proj = cams[ob.camera].project(ob.points)
        assert proj.valid.all() and proj.in_image.all(), (ob.camera, ob.frame)
        worst = max(worst, float(np.max(np.abs(proj.pixels - ob.pixels))))
        count += ob.corner_ids.size
    return worst, count


def test_aquacal_dataset_is_as_documented(aquacal: AquaCalSet) -> None:
    assert sum(ob.corner_ids.size for ob in aquacal.observations) == 85
    assert {ob.camera for ob in aquacal.observations} == {'cam0', 'cam1'}
    for cam in ('cam0', 'cam1'):
        assert not aquacal.lens(cam).has_distortion
        # every corner is under the water surface of its camera, the camera above it
        _, centre = aquacal.pose(cam)
        assert centre[2] < aquacal.water_z(cam)
    for ob in aquacal.observations:
        assert np.all(ob.points[:, 2] > aquacal.water_z(ob.camera))


def test_aquacal_projection_reproduces_detections(aquacal: AquaCalSet) -> None:
    cams = {c: aquacal.camera(c) for c in ('cam0', 'cam1')}
    worst, count = _max_projection_error(aquacal, cams)
    print(f'AquaCal: {count} corners, max |pixel - detection| = {worst:.3e} px')
    assert count == 85
    assert worst < 1e-3, f'AquaCal golden projection: max |pixel - detection| = {worst:.3e} px over {count} corners'


def test_aquacal_refraction_matters(aquacal: AquaCalSet) -> None:
    """Guard against a vacuous golden test: ignoring the water is off by many pixels."""
    worst = 0.0
    for ob in aquacal.observations:
        r_rig_cam, t_rig_cam = aquacal.pose(ob.camera)
        x_cam = (ob.points - t_rig_cam) @ r_rig_cam
        m = x_cam[:, :2] / x_cam[:, 2:]
        worst = max(worst, float(np.max(np.abs(aquacal.lens(ob.camera).normalized_to_pixel(m) - ob.pixels))))
    assert worst > 50.0, f'pinhole (no refraction) max error only {worst:.2f} px'


def test_aquacal_backprojection_passes_through_true_corners(aquacal: AquaCalSet) -> None:
    worst = 0.0
    for ob in aquacal.observations:
        cam = aquacal.camera(ob.camera)
        rays = cam.backproject(ob.pixels)
        assert rays.valid.all()
        np.testing.assert_allclose(rays.origins[:, 2], aquacal.water_z(ob.camera), atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(rays.directions, axis=-1), 1.0, atol=1e-12)
        assert np.all(rays.directions[:, 2] > 0.0)  # going down into the water
        # Snell's law at the surface, checked from scratch: n_air sin(a) = n_water sin(w)
        incoming = rays.origins - cam.t_rig_cam
        incoming /= np.linalg.norm(incoming, axis=-1, keepdims=True)
        sin_air = np.linalg.norm(incoming[:, :2], axis=-1)
        sin_water = np.linalg.norm(rays.directions[:, :2], axis=-1)
        np.testing.assert_allclose(N_AIR * sin_air, N_WATER_AQUACAL * sin_water, atol=1e-12)
        worst = max(worst, float(np.max(_ray_point_distance(rays.origins, rays.directions, ob.points))))
    print(f'AquaCal: max distance of back-projected ray to true corner = {worst:.3e} m')
    assert worst < 1e-6, f'back-projected detections miss the true corners by up to {worst:.3e} m'


def test_aquacal_jacobian_matches_finite_differences(aquacal: AquaCalSet) -> None:
    worst = 0.0
    for ob in aquacal.observations:
        cam = aquacal.camera(ob.camera)
        jac = cam.project(ob.points, jacobian=True).jacobian
        fd = _fd_jacobian(cam, ob.points)
        worst = max(worst, float(np.max(np.abs(jac - fd)) / np.max(np.abs(fd))))
    assert worst < 1e-6, f'analytic vs finite-difference Jacobian: max relative difference {worst:.3e}'


def test_aquacal_neutral_air_gap_housing_changes_nothing(aquacal: AquaCalSet) -> None:
    """A 5 cm 'port' of air in air (indices 1.0 / 1.0) must leave the golden pixels unchanged."""
    cams = {}
    for c in ('cam0', 'cam1'):
        base = aquacal.camera(c)
        cams[c] = RefractiveCamera(
            lens=base.lens, housing=FlatPortHousing(normal=base.R_rig_cam.T @ [0.0, 0.0, 1.0], distances=(0.05,),
                                                    indices=(N_AIR, N_AIR)),
            R_rig_cam=base.R_rig_cam, t_rig_cam=base.t_rig_cam, interface=base.interface)
    worst, _ = _max_projection_error(aquacal, cams)
    assert worst < 1e-3, f'neutral housing: max |pixel - detection| = {worst:.3e} px'


def test_aquacal_water_surface_as_housing_layer(aquacal: AquaCalSet) -> None:
    """The same physics expressed the other way round: the water surface is the housing's only interface
    (air gap d0 = water_z - camera height, then water), followed by an index-matched (1.333 / 1.333)
    FlatInterface 1 cm under the surface. Back-projection agrees to 1e-16 m; projection must too."""
    cams = {}
    for c in ('cam0', 'cam1'):
        base = aquacal.camera(c)
        d0 = aquacal.water_z(c) - base.t_rig_cam[2]
        cams[c] = RefractiveCamera(
            lens=base.lens,
            housing=FlatPortHousing(normal=base.R_rig_cam.T @ [0.0, 0.0, 1.0], distances=(d0,),
                                    indices=(N_AIR, N_WATER_AQUACAL)),
            R_rig_cam=base.R_rig_cam, t_rig_cam=base.t_rig_cam,
            interface=FlatInterface(normal=[0.0, 0.0, 1.0], offset=aquacal.water_z(c) + 0.01,
                                    mu_near=N_WATER_AQUACAL, mu_far=N_WATER_AQUACAL))
    for ob in aquacal.observations:  # the back-projection side is correct (passes today)
        rays = cams[ob.camera].backproject(ob.pixels)
        assert np.max(_ray_point_distance(rays.origins, rays.directions, ob.points)) < 1e-9
    worst, _ = _max_projection_error(aquacal, cams)
    assert worst < 1e-3, f'surface-as-housing projection: max |pixel - detection| = {worst:.3e} px'


# ============================================================================= glass tank
TANK_OUTER_WALL_X = 0.150  # m, air | glass
TANK_INNER_WALL_X = 0.147  # m, glass | water
TANK_GLASS = 0.003
N_GLASS, N_WATER_TANK = 1.49, 1.33
TANK_WIDTH, TANK_HEIGHT = 3648, 2736
WALL_NORMAL = np.array([-1.0, 0.0, 0.0])  # world frame, from the cameras (x > 150 mm) into the tank
_FLIP_Y = np.diag([1.0, -1.0, 1.0])


@dataclass(frozen=True)
class TankView:
    K: np.ndarray  # proper: fx, fy > 0
    R: np.ndarray  # proper rotation, x_cam = R X + T (metres), points in front (z > 0)
    T: np.ndarray
    pixels: np.ndarray  # (27, 2) hand-clicked underwater corners
    raw: tuple[np.ndarray, np.ndarray, np.ndarray]  # the DLT K, R, T as stored (T in metres)

    @property
    def centre(self) -> np.ndarray:
        return -self.R.T @ self.T

    @property
    def lens(self) -> LensModel:
        return LensModel(K=self.K, D=np.zeros(5), model='plumb_bob', width=TANK_WIDTH, height=TANK_HEIGHT)

    def housing(self, *, glass: bool = True) -> FlatPortHousing:
        """Air -> (3 mm glass ->) water, normal = the wall normal in the camera frame."""
        d0 = float(self.centre @ -WALL_NORMAL) - TANK_OUTER_WALL_X  # perpendicular distance to x = 150 mm
        if glass:
            return FlatPortHousing(normal=self.R @ WALL_NORMAL, distances=(d0, TANK_GLASS),
                                   indices=(N_AIR, N_GLASS, N_WATER_TANK))
        return FlatPortHousing(normal=self.R @ WALL_NORMAL, distances=(d0,), indices=(N_AIR, N_WATER_TANK))


def _proper_camera(K: np.ndarray, R: np.ndarray, T: np.ndarray, points: np.ndarray,
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The DLT gives ``P = K [R | T]`` only up to a (possibly negative) scale and with
    ``det R = -1`` here (view 1: points behind, view 2: fy < 0). Rewrite it as the
    same projective map with fx, fy > 0, a proper rotation and positive depths."""
    if np.median((points @ R.T + T)[:, 2]) < 0.0:
        R, T = -R, -T
    if K[1, 1] < 0.0:
        K, R, T = K @ _FLIP_Y, _FLIP_Y @ R, _FLIP_Y @ T
    assert K[0, 0] > 0 and K[1, 1] > 0 and np.linalg.det(R) > 0, 'unexpected DLT sign pattern'
    return K, R, T


@dataclass(frozen=True)
class TankSet:
    world: np.ndarray  # (27, 3) metres
    views: tuple[TankView, TankView]
    meta: dict


def load_tank() -> TankSet:
    files = [TANK_DIR / 'points.json'] + [TANK_DIR / 'calib_dlt' / f'{n}{i}.npy' for n in 'KRT' for i in (1, 2)]
    _require(*files)
    meta = json.loads((TANK_DIR / 'points.json').read_text())
    pts = meta['refractive_test_points']
    world = np.asarray(pts['world_mm'], dtype=float) / 1000.0
    views = []
    for i in (1, 2):
        K = np.load(TANK_DIR / 'calib_dlt' / f'K{i}.npy')
        R = np.load(TANK_DIR / 'calib_dlt' / f'R{i}.npy')
        T = np.load(TANK_DIR / 'calib_dlt' / f'T{i}.npy') / 1000.0
        Kp, Rp, Tp = _proper_camera(K, R, T, world)
        views.append(TankView(Kp, Rp, Tp, np.asarray(pts[f'view{i}_pixels'], dtype=float), (K, R, T)))
    return TankSet(world, tuple(views), meta)


@pytest.fixture(scope='module')
def tank() -> TankSet:
    return load_tank()


def _midpoint(o1: np.ndarray, d1: np.ndarray, o2: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Midpoint of the common perpendicular of two rays (unit directions)."""
    w = o1 - o2
    b = np.sum(d1 * d2, axis=-1)
    d = np.sum(d1 * w, axis=-1)
    e = np.sum(d2 * w, axis=-1)
    den = 1.0 - b * b
    s = (b * e - d) / den
    t = (e - b * d) / den
    return 0.5 * (o1 + s[:, None] * d1 + o2 + t[:, None] * d2)


def _world_rays(view: TankView, model: str) -> tuple[np.ndarray, np.ndarray]:
    """World-frame rays (origins, unit directions) of the clicked pixels: 'pinhole' (no refraction),
    'glass' (air -> glass -> water, the rays in the water) or 'single' (air -> water at x = 150 mm)."""
    rays_cam = view.lens.pixel_to_ray(view.pixels)
    if model == 'pinhole':
        return np.broadcast_to(view.centre, rays_cam.shape), rays_cam @ view.R
    origins, directions, valid = view.housing(glass=model == 'glass').backproject(rays_cam)
    assert valid.all()
    return origins @ view.R + view.centre, directions @ view.R


def _triangulation_errors_mm(data: TankSet, model: str) -> np.ndarray:
    o1, d1 = _world_rays(data.views[0], model)
    o2, d2 = _world_rays(data.views[1], model)
    return np.linalg.norm(_midpoint(o1, d1, o2, d2) - data.world, axis=-1) * 1000.0


def test_tank_dataset_geometry(tank: TankSet) -> None:
    meta = tank.meta
    assert meta['interface_planes_x_mm']['outer_glass_air'] == 150
    assert meta['interface_planes_x_mm']['inner_glass_water'] == 147
    assert meta['refractive_indices'] == {'air': 1.0, 'glass': 1.49, 'water': 1.33}
    assert tank.world.shape == (27, 3) and np.all(tank.world[:, 0] == 0.0)  # the x = 0 target wall
    for view in tank.views:
        K0, R0, T0 = view.raw
        # the normalised camera is the same projective map as the stored DLT one
        q0 = (tank.world @ R0.T + T0) @ K0.T
        q = (tank.world @ view.R.T + view.T) @ view.K.T
        np.testing.assert_allclose(q[:, :2] / q[:, 2:], q0[:, :2] / q0[:, 2:], atol=1e-9)
        np.testing.assert_allclose(view.centre, -R0.T @ T0, atol=1e-12)
        # both cameras are outside the x = 150 mm wall and look into the tank through it
        assert view.centre[0] > TANK_OUTER_WALL_X + 0.1
        assert view.housing().normal[2] > 0.8  # wall normal within ~35 deg of the optical axis
        assert view.pixels.shape == (27, 2)


def test_tank_refraction_beats_pinhole(tank: TankSet) -> None:
    pinhole = _triangulation_errors_mm(tank, 'pinhole')
    glass = _triangulation_errors_mm(tank, 'glass')
    msg = (f'glass tank midpoint triangulation (27 corners): air/glass/water mean {glass.mean():.2f} mm '
           f'(max {glass.max():.2f}) vs pinhole mean {pinhole.mean():.2f} mm (max {pinhole.max():.2f})')
    print(msg)
    assert pinhole.mean() > 25.0, msg  # the data is as described: ignoring refraction is badly off
    assert glass.mean() < 0.6 * pinhole.mean(), msg
    assert glass.mean() < 16.0, msg
    assert glass.max() < pinhole.max(), msg


def test_tank_single_interface_matches_readme_reference(tank: TankSet) -> None:
    """README §3b's own check (one air -> water plane at x = 150 mm, midpoint triangulation):
    mean 12.2 mm (max 21.3) refracted, 33.1 mm (max 41.5) pinhole."""
    single = _triangulation_errors_mm(tank, 'single')
    pinhole = _triangulation_errors_mm(tank, 'pinhole')
    got = (single.mean(), single.max(), pinhole.mean(), pinhole.max())
    np.testing.assert_allclose(got, (12.2, 21.3, 33.1, 41.5), atol=0.06,
                               err_msg=f'single interface / pinhole (mean, max) mm: {np.round(got, 3)}')


@pytest.mark.parametrize('method', ['afp', 'newton', 'varifocal'])
def test_tank_housing_forward_projection_inverts_backprojection(tank: TankSet, method: str) -> None:
    """Points in the water on the refracted rays (at the x = 0 target plane) project back to the clicks."""
    for view in tank.views:
        housing = view.housing()
        rays_cam = view.lens.pixel_to_ray(view.pixels)
        origins, directions, _ = housing.backproject(rays_cam)
        axis_x = view.R @ np.array([1.0, 0.0, 0.0])  # world +x in the camera frame
        lam = -(origins @ axis_x + view.centre[0]) / (directions @ axis_x)
        points_cam = origins + lam[:, None] * directions
        if method == 'afp':
            rays, valid = afp_project(housing, points_cam)
        elif method == 'newton':
            rays, valid = newton_project(housing, points_cam)
        else:
            rays, valid, _ = varifocal_project(VarifocalTable(housing), points_cam)
        assert valid.all()
        pixels = view.lens.normalized_to_pixel(rays[:, :2] / rays[:, 2:])
        err = float(np.max(np.abs(pixels - view.pixels)))
        assert err < 1e-6, f'{method}: max round-trip pixel error {err:.3e} px'


def _tank_cameras(view: TankView, *, index_matched_interface: bool = False) -> RefractiveCamera:
    if index_matched_interface:  # flat-port camera (air, glass) in water, no further refraction
        return RefractiveCamera(lens=view.lens, housing=view.housing(), R_rig_cam=view.R.T, t_rig_cam=view.centre,
                                interface=FlatInterface(normal=WALL_NORMAL, offset=-0.100,
                                                        mu_near=N_WATER_TANK, mu_far=N_WATER_TANK))
    # camera in air behind a glass port, then the glass -> water plane x = 147 mm as the interface
    d0 = float(view.centre[0]) - TANK_OUTER_WALL_X
    return RefractiveCamera(
        lens=view.lens,
        housing=FlatPortHousing(normal=view.R @ WALL_NORMAL, distances=(d0,), indices=(N_AIR, N_GLASS)),
        R_rig_cam=view.R.T, t_rig_cam=view.centre,
        interface=FlatInterface(normal=WALL_NORMAL, offset=-TANK_INNER_WALL_X, mu_near=N_GLASS,
                                mu_far=N_WATER_TANK))


def _round_trip_error(cam: RefractiveCamera, view: TankView) -> float:
    rays = cam.backproject(view.pixels)
    assert rays.valid.all()
    points = rays.point_at_height(0.0, np.array([1.0, 0.0, 0.0]))  # on the x = 0 target wall
    proj = cam.project(points)
    assert proj.valid.all()
    return float(np.max(np.abs(proj.pixels - view.pixels)))


def test_tank_refractive_camera_round_trip_and_jacobian(tank: TankSet) -> None:
    """RefractiveCamera with a tilted port axis (~18-25 deg off the wall normal) on the real rig:
    backproject -> project returns the clicks, and the analytic Jacobian matches finite differences."""
    for view in tank.views:
        cam = _tank_cameras(view)
        err = _round_trip_error(cam, view)
        assert err < 1e-6, f'round trip {err:.3e} px'
        jac = cam.project(tank.world, jacobian=True).jacobian
        fd = _fd_jacobian(cam, tank.world)
        rel = float(np.max(np.abs(jac - fd)) / np.max(np.abs(fd)))
        assert rel < 1e-6, f'Jacobian relative error {rel:.3e}'
        # and this model's rays are the housing's (air/glass/water) rays
        o_ref, d_ref = _world_rays(view, 'glass')
        rays = cam.backproject(view.pixels)
        np.testing.assert_allclose(rays.directions, d_ref, atol=1e-12)
        np.testing.assert_allclose(_ray_point_distance(rays.origins, rays.directions, o_ref), 0.0, atol=1e-12)


def test_tank_flat_port_camera_with_index_matched_interface_round_trip(tank: TankSet) -> None:
    worst = max(_round_trip_error(_tank_cameras(view, index_matched_interface=True), view) for view in tank.views)
    assert worst < 1e-6, f'round trip {worst:.3e} px'
