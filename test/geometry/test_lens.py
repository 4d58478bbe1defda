"""Tests of wavy_triangulation.geometry.lens against independently written distortion equations."""
from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from wavy_triangulation.errors import GeometryError, InputError
from wavy_triangulation.geometry.lens import LensModel

REPO = Path(__file__).resolve().parents[2]
from conftest import EXTERNAL  # noqa: E402 - ../shared/external or WAVY_TRIANGULATION_EXTERNAL
BAG_DIR = EXTERNAL / 'mcap_rosbag2' / 'rosbags-rs' / 'test_bag_mcap'
KB_YAML = EXTERNAL / 'refractive_flat' / 'pinax_flatport_underwater_frame' / 'camera_left_inair_kannala_brandt.yaml'

K_TEST = np.array([[600.0, 0.0, 322.5], [0.0, 605.0, 241.0], [0.0, 0.0, 1.0]])
PLUMB_BOB = [-0.28, 0.07, 1e-3, -5e-4, 0.0]
RATIONAL = [0.45, -0.12, 1e-3, -5e-4, 0.01, 0.75, -0.06, 0.02]
FISHEYE = [-0.01, 0.003, -0.001, 0.0002]


def lenses() -> dict[str, LensModel]:
    return {
        'plumb_bob': LensModel(K_TEST, PLUMB_BOB, 'plumb_bob', 640, 480),
        'rational_polynomial': LensModel(K_TEST, RATIONAL, 'rational_polynomial', 640, 480),
        'equidistant': LensModel(K_TEST, FISHEYE, 'equidistant', 640, 480),
    }


# ---- independent truth --------------------------------------------------------------------------
def brown_conrady(m: np.ndarray, d: list[float]) -> np.ndarray:
    """x_d = x (1+k1 r2+k2 r4+k3 r6)/(1+k4 r2+k5 r4+k6 r6) + 2 p1 x y + p2 (r2 + 2 x^2), and y alike."""
    k1, k2, p1, p2, k3, k4, k5, k6 = (list(d) + [0.0] * 8)[:8]
    x, y = m[..., 0], m[..., 1]
    r2 = x**2 + y**2
    radial = (1 + k1 * r2 + k2 * r2**2 + k3 * r2**3) / (1 + k4 * r2 + k5 * r2**2 + k6 * r2**3)
    return np.stack([x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x**2),
                     y * radial + p1 * (r2 + 2 * y**2) + 2 * p2 * x * y], axis=-1)


def kannala_brandt(m: np.ndarray, k: list[float]) -> np.ndarray:
    """theta_d = theta (1 + k1 th^2 + k2 th^4 + k3 th^6 + k4 th^8), r_d = theta_d along m."""
    r = np.linalg.norm(m, axis=-1)
    th = np.arctan(r)
    th_d = th * (1 + k[0] * th**2 + k[1] * th**4 + k[2] * th**6 + k[3] * th**8)
    return m * (th_d / r)[..., None]


def apply_k(K: np.ndarray, md: np.ndarray) -> np.ndarray:
    return np.stack([K[0, 0] * md[..., 0] + K[0, 1] * md[..., 1] + K[0, 2], K[1, 1] * md[..., 1] + K[1, 2]], axis=-1)


def image_grid(width: int, height: int, n: int = 41) -> np.ndarray:
    uu, vv = np.meshgrid(np.linspace(0.0, width - 1.0, n), np.linspace(0.0, height - 1.0, n))
    return np.stack([uu, vv], axis=-1)


def load_kannala_brandt_yaml(path: Path) -> LensModel:
    """CamOdoCal KANNALA_BRANDT: theta_d = theta + k2 th^3 + k3 th^5 + k4 th^7 + k5 th^9 -> OpenCV fisheye."""
    text = path.read_text()
    assert re.search(r'model_type:\s*KANNALA_BRANDT', text)
    val = {key: float(v) for key, v in re.findall(r'^\s*(\w+):\s*([-+0-9.eE]+)\s*$', text, flags=re.M)}
    K = np.array([[val['mu'], 0.0, val['u0']], [0.0, val['mv'], val['v0']], [0.0, 0.0, 1.0]])
    return LensModel(K, [val['k2'], val['k3'], val['k4'], val['k5']], 'equidistant',
                     int(val['image_width']), int(val['image_height']))


# ---- forward model --------------------------------------------------------------------------------
@pytest.mark.parametrize('model', ['plumb_bob', 'rational_polynomial', 'equidistant'])
def test_normalized_to_pixel_matches_written_out_equations(model: str) -> None:
    rng = np.random.default_rng(1)
    m = rng.uniform(-0.7, 0.7, size=(3, 200, 2))
    K = K_TEST.copy()
    K[0, 1] = 0.7  # skew is part of the model too
    coeffs = {'plumb_bob': PLUMB_BOB, 'rational_polynomial': RATIONAL, 'equidistant': FISHEYE}[model]
    lens = LensModel(K, coeffs, model, 640, 480)
    md = kannala_brandt(m, coeffs) if model == 'equidistant' else brown_conrady(m, coeffs)
    got = lens.normalized_to_pixel(m)
    assert got.shape == (3, 200, 2)
    np.testing.assert_allclose(got, apply_k(K, md), rtol=1e-9, atol=0)


def test_plumb_bob_with_fewer_coefficients_is_zero_padded() -> None:
    m = np.random.default_rng(2).uniform(-0.5, 0.5, size=(50, 2))
    lens = LensModel(K_TEST, [-0.2, 0.05], 'plumb_bob', 640, 480)
    assert lens.D.tolist() == [-0.2, 0.05, 0.0, 0.0, 0.0]
    np.testing.assert_allclose(lens.normalized_to_pixel(m), apply_k(K_TEST, brown_conrady(m, [-0.2, 0.05])),
                               rtol=1e-12)


@pytest.mark.parametrize('model', ['plumb_bob', 'rational_polynomial', 'equidistant'])
def test_forward_and_jacobian_agree_with_opencv_project_points(model: str) -> None:
    lens = lenses()[model]
    m = np.random.default_rng(3).uniform(-0.6, 0.6, size=(40, 2))
    obj = np.concatenate([m, np.ones((40, 1))], axis=1).reshape(-1, 1, 3)
    zero = np.zeros(3)
    if model == 'equidistant':
        px, jac = cv2.fisheye.projectPoints(obj, zero, zero, lens.K, lens.D)
    else:
        px, jac = cv2.projectPoints(obj, zero, zero, lens.K, lens.D)
    pixels, J = lens.normalized_to_pixel_jacobian(m)
    np.testing.assert_allclose(lens.normalized_to_pixel(m), px.reshape(-1, 2), rtol=1e-12)
    np.testing.assert_allclose(pixels, px.reshape(-1, 2), rtol=1e-12)
    # d pixel / d tvec at Z = 1: d/dX = d/dmx, d/dY = d/dmy. Column layouts:
    # projectPoints [rvec 0:3, tvec 3:6, f, c, dist]; fisheye [f 0:2, c 2:4, k 4:8, om 8:11, T 11:14, alpha]
    t0 = 11 if model == 'equidistant' else 3
    cv_J = jac.reshape(40, 2, -1)[:, :, t0:t0 + 2]
    np.testing.assert_allclose(J, cv_J, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize('model', ['plumb_bob', 'rational_polynomial', 'equidistant'])
def test_jacobian_matches_central_differences(model: str) -> None:
    lens = lenses()[model]
    m = np.random.default_rng(4).uniform(-0.6, 0.6, size=(2, 30, 2))
    m[0, 0] = [1e-10, -2e-10]  # near the optical axis (fisheye small-r branch)
    m[0, 1] = [0.0, 0.0]
    h = 1e-6
    fd = np.empty(m.shape[:-1] + (2, 2))
    for j in range(2):
        step = np.zeros(2)
        step[j] = h
        fd[..., :, j] = (lens.normalized_to_pixel(m + step) - lens.normalized_to_pixel(m - step)) / (2 * h)
    pixels, J = lens.normalized_to_pixel_jacobian(m)
    assert J.shape == (2, 30, 2, 2)
    np.testing.assert_allclose(pixels, lens.normalized_to_pixel(m), rtol=1e-15)
    scale = np.abs(fd).max(axis=(-2, -1), keepdims=True)
    assert np.max(np.abs(J - fd) / scale) < 1e-6


def test_pinhole_is_exactly_k_times_homogeneous_point() -> None:
    lens = LensModel.pinhole(fx=525.0, fy=530.0, cx=319.5, cy=239.5, width=640, height=480)
    assert not lens.has_distortion and lens.D.tolist() == [0.0] * 5
    m = np.random.default_rng(5).normal(size=(100, 2))
    hom = np.concatenate([m, np.ones((100, 1))], axis=1) @ lens.K.T
    np.testing.assert_array_equal(lens.normalized_to_pixel(m), hom[:, :2])
    px, J = lens.normalized_to_pixel_jacobian(m)
    np.testing.assert_array_equal(J, np.broadcast_to(lens.K[:2, :2], (100, 2, 2)))
    np.testing.assert_allclose(lens.pixel_to_normalized(px), m, rtol=1e-14, atol=1e-15)
    # all-zero coefficients are no distortion as well
    assert not LensModel(lens.K, np.zeros(8), 'rational_polynomial', 640, 480).has_distortion
    assert LensModel(lens.K, np.zeros(4), 'equidistant', 640, 480).has_distortion  # r_d = theta


# ---- inverse ------------------------------------------------------------------------------------
@pytest.mark.parametrize('model', ['plumb_bob', 'rational_polynomial', 'equidistant'])
def test_round_trip_over_the_whole_image(model: str) -> None:
    lens = lenses()[model]
    u = image_grid(lens.width, lens.height)
    m = lens.pixel_to_normalized(u)
    assert m.shape == u.shape and np.all(np.isfinite(m))
    assert np.max(np.abs(lens.normalized_to_pixel(m) - u)) < 1e-9
    # and the other way round, normalized -> pixel -> normalized
    m2 = lens.pixel_to_normalized(lens.normalized_to_pixel(m))
    np.testing.assert_allclose(m2, m, atol=1e-12, rtol=0)


def test_inverse_handles_shapes_empty_and_nan() -> None:
    lens = lenses()['plumb_bob']
    assert lens.pixel_to_normalized(np.zeros((0, 2))).shape == (0, 2)
    assert lens.normalized_to_pixel(np.zeros((0, 2))).shape == (0, 2)
    assert lens.normalized_to_pixel_jacobian(np.zeros((0, 2)))[1].shape == (0, 2, 2)
    assert lens.pixel_to_ray(np.zeros((4, 0, 2))).shape == (4, 0, 3)
    single = lens.pixel_to_normalized(np.array([100.0, 50.0]))
    assert single.shape == (2,)
    u = np.array([[[100.0, 50.0], [np.nan, 3.0]], [[np.inf, 1.0], [600.0, 400.0]]])
    for name, lens in lenses().items():
        m = lens.pixel_to_normalized(u)
        assert m.shape == (2, 2, 2)
        assert np.all(np.isnan(m[0, 1])) and np.all(np.isnan(m[1, 0])), name
        assert np.all(np.isfinite(m[0, 0])) and np.all(np.isfinite(m[1, 1])), name
        np.testing.assert_allclose(m[0, 0], lens.pixel_to_normalized(np.array([100.0, 50.0])), rtol=0, atol=0)
        px = lens.normalized_to_pixel(np.array([[np.nan, 0.1], [0.1, 0.1]]))
        assert np.all(np.isnan(px[0])) and np.all(np.isfinite(px[1]))
    with pytest.raises(ValueError, match='u must have shape'):
        lens.pixel_to_normalized(np.zeros((5, 3)))


def test_pixels_beyond_the_lens_fold_are_nan_not_wrong() -> None:
    # plumb_bob with k1 < 0: r_d(r) = r (1 + k1 r^2 + k2 r^4) has a maximum; far beyond it there is no inverse
    lens = LensModel(K_TEST, [-0.4, 0.0, 0.0, 0.0, 0.0], 'plumb_bob', 640, 480)
    r_max = np.sqrt(1 / (3 * 0.4))
    rd_max = r_max * (1 - 0.4 * r_max**2)
    u = apply_k(K_TEST, np.array([[1.5 * rd_max, 0.0], [0.9 * rd_max, 0.0]]))
    m = lens.pixel_to_normalized(u)
    assert np.all(np.isnan(m[0]))
    assert abs(m[1, 0]) < r_max and np.max(np.abs(lens.normalized_to_pixel(m[1]) - u[1])) < 1e-9
    fisheye = lenses()['equidistant']
    assert np.all(np.isnan(fisheye.pixel_to_normalized(np.array([5000.0, 5000.0]))))


def test_pixel_to_ray_unit_optical_frame() -> None:
    lens = lenses()['rational_polynomial']
    u = image_grid(640, 480, 9)
    rays = lens.pixel_to_ray(u)
    assert rays.shape == (9, 9, 3)
    np.testing.assert_allclose(np.linalg.norm(rays, axis=-1), 1.0, rtol=1e-15)
    assert np.all(rays[..., 2] > 0)
    m = rays[..., :2] / rays[..., 2:]
    np.testing.assert_allclose(lens.normalized_to_pixel(m), u, atol=1e-9)
    centre = lens.pixel_to_ray(np.array([K_TEST[0, 2], K_TEST[1, 2]]))
    np.testing.assert_allclose(centre, [0.0, 0.0, 1.0], atol=1e-15)
    # x right, y down: a pixel right of and below the principal point looks +x, +y
    r = lens.pixel_to_ray(np.array([500.0, 400.0]))
    assert r[0] > 0 and r[1] > 0


def test_fast_enough() -> None:
    import time
    lens = lenses()['rational_polynomial']
    m = np.random.default_rng(6).uniform(-0.5, 0.5, size=(100_000, 2))
    lens.normalized_to_pixel(m[:10])
    t0 = time.perf_counter()
    lens.normalized_to_pixel(m)
    assert time.perf_counter() - t0 < 0.1  # a few ms in practice; loose for slow CI


# ---- CameraInfo -------------------------------------------------------------------------------
def test_from_rclpy_camera_info() -> None:
    CameraInfo = pytest.importorskip('sensor_msgs.msg').CameraInfo
    info = CameraInfo()
    info.width, info.height = 1280, 720
    info.distortion_model = 'rational_polynomial'
    info.k = [900.0, 0.0, 640.5, 0.0, 905.0, 360.5, 0.0, 0.0, 1.0]
    info.d = RATIONAL
    lens = LensModel.from_camera_info(info)
    assert (lens.model, lens.width, lens.height) == ('rational_polynomial', 1280, 720)
    np.testing.assert_array_equal(lens.K, np.reshape(info.k, (3, 3)))
    np.testing.assert_array_equal(lens.D, RATIONAL)
    assert not lens.K.flags.writeable and not lens.D.flags.writeable
    assert lens.K.dtype == np.float64 and lens.D.dtype == np.float64
    u = image_grid(1280, 720, 21)
    assert np.max(np.abs(lens.normalized_to_pixel(lens.pixel_to_normalized(u)) - u)) < 1e-9

    pin = CameraInfo()  # default message: empty distortion_model and d -> pinhole, but K all zero
    with pytest.raises(InputError, match=r'CameraInfo\.k: fx must be > 0'):
        LensModel.from_camera_info(pin)
    pin.k = [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]
    pin.width, pin.height = 640, 480
    lens = LensModel.from_camera_info(pin)
    assert not lens.has_distortion
    pin.d = [0.1, 0.0, 0.0, 0.0, 0.0]
    with pytest.raises(InputError, match=r'CameraInfo\.distortion_model'):
        LensModel.from_camera_info(pin)


def test_from_camera_info_bad_fields_name_the_field() -> None:
    good = dict(k=[500.0, 0, 320, 0, 500, 240, 0, 0, 1], d=[0.1, 0.0, 0.0, 0.0, 0.0],
                distortion_model='plumb_bob', width=640, height=480)
    assert LensModel.from_camera_info(SimpleNamespace(**good)).has_distortion
    cases = {
        'k': ([1.0, 2.0], r'CameraInfo\.k'),
        'd': ([0.1, float('nan'), 0.0, 0.0, 0.0], r'CameraInfo\.d'),
        'distortion_model': ('fisheye62', r"CameraInfo\.distortion_model.*'fisheye62'"),
        'width': (0, r'CameraInfo\.width'),
        'height': (-3, r'CameraInfo\.height'),
    }
    for field, (value, pattern) in cases.items():
        with pytest.raises(InputError, match=pattern):
            LensModel.from_camera_info(SimpleNamespace(**{**good, field: value}))
    missing = {key: v for key, v in good.items() if key != 'd'}
    with pytest.raises(InputError, match=r'CameraInfo\.d missing'):
        LensModel.from_camera_info(SimpleNamespace(**missing))
    with pytest.raises(InputError, match=r'CameraInfo\.d'):
        LensModel.from_camera_info(SimpleNamespace(**{**good, 'd': None}))


def _bag_camera_info_mcap():
    if not BAG_DIR.is_dir():
        pytest.skip(f'shared test data absent: {BAG_DIR} (needs ../shared/external next to the repo)')
    make_reader = pytest.importorskip('mcap.reader').make_reader
    DecoderFactory = pytest.importorskip('mcap_ros2.decoder').DecoderFactory
    (path,) = sorted(BAG_DIR.glob('*.mcap'))
    with path.open('rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, _channel, _message, msg in reader.iter_decoded_messages():
            if schema.name == 'sensor_msgs/msg/CameraInfo':
                return msg
    pytest.fail(f'no sensor_msgs/msg/CameraInfo in {path}')


def _check_bag_lens(lens: LensModel) -> None:
    assert (lens.model, lens.width, lens.height) == ('plumb_bob', 640, 480)
    np.testing.assert_array_equal(lens.K, [[525.0, 0.0, 320.0], [0.0, 525.0, 240.0], [0.0, 0.0, 1.0]])
    u = image_grid(640, 480)
    m = lens.pixel_to_normalized(u)
    assert np.max(np.abs(lens.normalized_to_pixel(m) - u)) < 1e-9
    md = brown_conrady(m, list(lens.D))
    np.testing.assert_allclose(apply_k(lens.K, md), u, atol=1e-9)


def test_from_camera_info_in_real_mcap_bag() -> None:
    lens = LensModel.from_camera_info(_bag_camera_info_mcap())
    _check_bag_lens(lens)


def test_from_camera_info_via_rosbags() -> None:
    if not BAG_DIR.is_dir():
        pytest.skip(f'shared test data absent: {BAG_DIR} (needs ../shared/external next to the repo)')
    highlevel = pytest.importorskip('rosbags.highlevel')
    typesys = pytest.importorskip('rosbags.typesys')
    store = typesys.get_typestore(typesys.Stores.ROS2_JAZZY)
    with highlevel.AnyReader([BAG_DIR], default_typestore=store) as reader:
        conns = [c for c in reader.connections if c.msgtype == 'sensor_msgs/msg/CameraInfo']
        assert conns, 'no CameraInfo topic in the bag'
        _conn, _t, raw = next(iter(reader.messages(connections=conns)))
        msg = reader.deserialize(raw, conns[0].msgtype)
    lens = LensModel.from_camera_info(msg)
    _check_bag_lens(lens)
    assert lens == LensModel.from_camera_info(_bag_camera_info_mcap())


def test_real_inair_kannala_brandt_round_trip() -> None:
    if not KB_YAML.is_file():
        pytest.skip(f'shared test data absent: {KB_YAML} (needs ../shared/external next to the repo)')
    lens = load_kannala_brandt_yaml(KB_YAML)
    assert (lens.width, lens.height) == (1024, 768)
    u = image_grid(1024, 768, 51)
    m = lens.pixel_to_normalized(u)
    assert np.all(np.isfinite(m))
    assert np.max(np.abs(lens.normalized_to_pixel(m) - u)) < 1e-9
    np.testing.assert_allclose(apply_k(lens.K, kannala_brandt(m, list(lens.D))), u, atol=1e-9)
    # CamOdoCal's own form theta + k2 th^3 + k3 th^5 + k4 th^7 + k5 th^9 at the corner pixel
    k2, k3, k4, k5 = lens.D
    th = np.arctan(np.linalg.norm(m[0, 0]))
    th_d = th + k2 * th**3 + k3 * th**5 + k4 * th**7 + k5 * th**9
    r_px = np.hypot((u[0, 0, 0] - lens.K[0, 2]) / lens.K[0, 0], (u[0, 0, 1] - lens.K[1, 2]) / lens.K[1, 1])
    assert abs(th_d - r_px) < 1e-12


# ---- validation -----------------------------------------------------------------------------------
@pytest.mark.parametrize(('kwargs', 'pattern'), [
    (dict(K=[[0.0, 0, 320], [0, 500, 240], [0, 0, 1]]), r'LensModel\.K: fx must be > 0'),
    (dict(K=[[-5.0, 0, 320], [0, 500, 240], [0, 0, 1]]), r'LensModel\.K: fx must be > 0'),
    (dict(K=[[500.0, 0, 320], [0, 0, 240], [0, 0, 1]]), r'LensModel\.K: fy must be > 0'),
    (dict(K=[[500.0, 0, 320], [0, 500, 240], [0, 0, 2]]), r'LensModel\.K'),
    (dict(K=[[500.0, 0, np.nan], [0, 500, 240], [0, 0, 1]]), r'LensModel\.K'),
    (dict(K=np.eye(2)), r'LensModel\.K'),
    (dict(D=[0.1, np.nan, 0, 0, 0]), r'LensModel\.D'),
    (dict(D=[0.1] * 6), r'LensModel\.D: plumb_bob takes .* got 6'),
    (dict(D=[0.1] * 5, model='rational_polynomial'), r'LensModel\.D: rational_polynomial takes .* got 5'),
    (dict(D=[0.1] * 5, model='equidistant'), r'LensModel\.D: equidistant takes 4 coefficients, got 5'),
    (dict(D=[], model='equidistant'), r'LensModel\.D'),
    (dict(model='foo'), r"LensModel\.model: unknown distortion_model 'foo' \(expected one of"),
    (dict(width=0), r'LensModel\.width'),
    (dict(height=-1), r'LensModel\.height'),
    (dict(width=640.5), r'LensModel\.width'),
])
def test_invalid_parameters_name_the_field(kwargs: dict, pattern: str) -> None:
    args = dict(K=K_TEST, D=PLUMB_BOB, model='plumb_bob', width=640, height=480)
    args.update(kwargs)
    with pytest.raises(GeometryError, match=pattern):  # a lens that cannot be built: one kind
        LensModel(**args)


def test_stored_arrays_are_read_only_copies() -> None:
    K = K_TEST.copy()
    D = np.array(PLUMB_BOB)
    lens = LensModel(K, D, 'plumb_bob', 640, 480)
    K[0, 0] = 1.0
    D[0] = 9.0
    assert lens.K[0, 0] == 600.0 and lens.D[0] == -0.28
    with pytest.raises(ValueError):
        lens.K[0, 0] = 1.0
    with pytest.raises(AttributeError):
        lens.model = 'equidistant'  # type: ignore[misc]
    assert lens == LensModel(K_TEST, PLUMB_BOB, 'plumb_bob', 640, 480)
    assert lens == LensModel(K_TEST, np.array([PLUMB_BOB]), 'plumb_bob', 640, 480)  # OpenCV's (1, 5)
    assert hash(lens) == hash(LensModel(K_TEST, PLUMB_BOB, 'plumb_bob', 640, 480))


def test_camera_info_errors_show_plain_numbers() -> None:
    # CameraInfo fields come as numpy values: a message must not read "np.float64(-500.0)"
    from types import SimpleNamespace
    info = SimpleNamespace(k=np.array([-500.0, 0, 320, 0, 500, 240, 0, 0, 1]), d=np.zeros(5),
                           distortion_model='plumb_bob', width=np.uint32(640), height=np.uint32(480))
    for bad, text in (({}, 'fx must be > 0, got -500'), ({'k': np.array([500.0, 0, 320, 0, 500, 240, 0, 0, 1]),
                                                          'width': np.int64(-3)}, 'got -3')):
        with pytest.raises(InputError) as err:
            LensModel.from_camera_info(SimpleNamespace(**{**vars(info), **bad}))
        assert text in str(err.value) and 'np.' not in str(err.value), str(err.value)
