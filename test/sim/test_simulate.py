"""Scenario -> bag: topics, stamps, both bag readers agree, ground truth matches the rendered images."""
from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest

from wavy_triangulation.bag import read_messages
from wavy_triangulation.cli import main
from wavy_triangulation.estimation.synthetic_tracks import pool_rig
from wavy_triangulation.sim.distorted_projection import project_through_surface
from wavy_triangulation.sim.renderer import RenderSettings, render
from wavy_triangulation.sim.scenario import load_scenario
from wavy_triangulation.sim.scene import PlanarTarget, Scene
from wavy_triangulation.sim.wave_surface import WaveSurface
from wavy_triangulation.errors import InputError

TINY = Path(__file__).with_name('tiny_scenario.yaml')


@pytest.fixture(scope='module')
def tiny_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp('sim') / 'tiny'
    assert main(['simulate', str(TINY), '--output', str(out), '--supersample', '1']) == 0
    return out


def test_bag_has_the_design_topics_and_stamps(tiny_bag: Path) -> None:
    items = list(read_messages(tiny_bag))
    counts = Counter(i.topic for i in items)
    for view in ('left', 'right'):
        assert counts[f'/stereo/{view}/image_raw/compressed'] == 3
        assert counts[f'/stereo/{view}/camera_info'] == 3
    assert counts['/rig/pressure'] == 1 and counts['/rig/imu'] == 5  # 0.1 s at 10 Hz and 50 Hz
    stamps = [i.log_time_ns for i in items]
    assert stamps == sorted(stamps)
    left = [i for i in items if i.topic == '/stereo/left/image_raw/compressed']
    right = [i for i in items if i.topic == '/stereo/right/image_raw/compressed']
    assert all(r.log_time_ns - lt.log_time_ns == 3_000_000 for lt, r in zip(left, right))
    img = cv2.imdecode(np.asarray(left[0].message.data, dtype=np.uint8), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (120, 160) and left[0].message.format == 'png'


def test_rosbags_and_mcap_read_the_same_messages(tiny_bag: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    ours = [(i.topic, i.log_time_ns) for i in read_messages(tiny_bag)]
    mcap_file = next(tiny_bag.glob('*.mcap'))
    with mcap_file.open('rb') as f:
        theirs = [(c.topic, m.log_time) for _, c, m, _ in
                  make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(log_time_order=True)]
    assert sorted(ours) == sorted(theirs)
    # and the image payloads are byte-identical
    with mcap_file.open('rb') as f:
        png = [bytes(d.data) for _, c, _, d in make_reader(f, decoder_factories=[DecoderFactory()])
               .iter_decoded_messages(topics=['/stereo/left/image_raw/compressed'])]
    mine = [bytes(np.asarray(i.message.data, dtype=np.uint8))
            for i in read_messages(tiny_bag, topics=['/stereo/left/image_raw/compressed'])]
    assert png == mine


def test_sidecar_is_consistent_with_the_scenario(tiny_bag: Path) -> None:
    truth = json.loads((tiny_bag / 'ground_truth.json').read_text())
    sc = load_scenario(TINY)
    pts = np.array(truth['points'])  # (F, P, 3)
    flat = np.array(truth['flat_pixels'])  # (F, V, P, 2)
    np.testing.assert_allclose(flat[0, 0], sc.cameras[0].project(pts[0]).pixels, atol=1e-9)
    dist = np.array(truth['distorted_pixels'], dtype=float)
    assert dist.shape == (3, 2, pts.shape[1], 2) and np.isfinite(dist).mean() > 0.9
    again, _ = project_through_surface(sc.cameras[1], sc.surface, sc.frame_time(2), pts[2])
    np.testing.assert_allclose(dist[2, 1], again, atol=1e-6)


def test_true_distorted_pixel_is_where_the_renderer_puts_the_point() -> None:
    """A small bright square on a dark board under ripples: its image centroid is its true pixel."""
    cam = pool_rig(size=(320, 240), focal_px=250.0)[0]
    surface = WaveSurface.lab(ripples=[(0.0015, 0.1, 0.3, 0.0), (0.0008, 0.06, 2.0, 0.5)])
    centre = np.array([-0.05, 0.03, 1.1])
    board = PlanarTarget(center=centre + [0, 0, 0.001], size=(0.6, 0.6), texture=np.zeros((8, 8)))
    dot = PlanarTarget(center=centre, size=(0.012, 0.012), texture=np.ones((8, 8)))
    scene = Scene([dot, board], sky=0.0, dark_water=0.0)
    for t in (0.0, 0.1, 0.2):
        img = render(cam, surface, t, scene, RenderSettings(supersample=4, noise_sigma=0.0)).astype(float)
        ys, xs = np.nonzero(img > 0)
        w = img[ys, xs]
        centroid = np.array([np.sum(xs * w), np.sum(ys * w)]) / w.sum()
        truth, ok = project_through_surface(cam, surface, t, centre[None])
        assert ok[0]
        assert np.linalg.norm(centroid - truth[0]) < 0.2
        assert np.linalg.norm(truth[0] - cam.project(centre[None]).pixels[0]) > 0.5  # the waves moved it


def test_bad_scenarios_are_one_line_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(['simulate', 'no_such_scenario', '--output', str(tmp_path / 'x')]) == 2
    assert 'scenario not found' in capsys.readouterr().err
    bad = tmp_path / 'bad.yaml'
    bad.write_text(TINY.read_text().replace('depth: 0.12', 'depth: -1'))
    assert main(['simulate', str(bad), '--output', str(tmp_path / 'y')]) == 2
    err = capsys.readouterr().err
    assert 'rig.depth' in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize('name', ['pool', 'paper', 'calm', 'lab_tank', 'rough', 'static', 'checkerboard'])
def test_bundled_scenarios_load(name: str) -> None:
    sc = load_scenario(name)
    assert sc.frames >= 1 and len(sc.cameras) == 2 and sc.scene.targets
    pts = np.array([t.center for t in sc.scene.targets])
    assert all(cam.project(pts).valid.all() for cam in sc.cameras)  # every target is in view


def test_checkerboard_scenario_renders_a_detectable_board_at_its_projection() -> None:
    """No water surface (air index = water index): the board's corners land where the port model puts them."""
    sc = load_scenario('checkerboard')
    board = sc.scene.targets[0]
    cam = sc.cameras[0]
    img = render(cam, sc.surface, 0.0, sc.scene, RenderSettings(supersample=2, noise_sigma=0.0))
    ok, corners = cv2.findChessboardCornersSB(img, (9, 7))
    assert ok
    a = (np.arange(1, 10) / 10 - 0.5) * board.size[0]
    b = (np.arange(1, 8) / 8 - 0.5) * board.size[1]
    pts = np.array([board.center + u * board.u_axis + v * board.v_axis for v in b for u in a])
    proj = cam.project(pts).pixels
    err = np.min(np.linalg.norm(corners.reshape(-1, 2)[:, None] - proj[None], axis=-1), axis=1)
    assert err.mean() < 0.15


def test_targets_with_poses_move_between_frames() -> None:
    sc = load_scenario('checkerboard')
    assert sc.frames == 36
    a, b = sc.scene_at(0).targets[0], sc.scene_at(1).targets[0]
    assert not np.allclose(a.center, b.center) and not np.allclose(a.normal, b.normal)
    np.testing.assert_allclose(sc.scene_at(36).targets[0].center, a.center)  # poses cycle
    for f in range(sc.frames):  # the whole board in view of both cameras (0-11), of the left (12-23), the right
        t = sc.scene_at(f).targets[0]
        corners = [t.center + sx * 0.5 * t.size[0] * t.u_axis + sy * 0.5 * t.size[1] * t.v_axis
                   for sx in (-1, 1) for sy in (-1, 1)]
        seen = [bool(cam.project(np.array(corners)).in_image.all()) for cam in sc.cameras]
        assert seen == ([True, True] if f < 12 else [True, False] if f < 24 else [False, True]), f


def test_the_mcap_log_is_written_in_stamp_order(tiny_bag: Path) -> None:
    from mcap.reader import make_reader

    with next(tiny_bag.glob('*.mcap')).open('rb') as f:
        times = [m.log_time for _, _, m in make_reader(f).iter_messages(log_time_order=False)]
    assert len(times) > 10 and times == sorted(times)  # pressure and IMU interleaved with the frames


def test_wave_keys_are_checked_and_wind_direction_is_in_degrees(tmp_path: Path) -> None:
    spec = TINY.read_text().split('waves:')[0]
    good = tmp_path / 'good.yaml'
    good.write_text(spec + 'waves: {mode: spectral, domain: 2.0, grid: 64, wind_direction: 90, spreading: 2}\n'
                    + 'targets:\n  - {center: [0.0, 0.0, 1.2], size: [1.2, 1.0]}\n')
    assert load_scenario(good).surface.parameters.wind_direction == pytest.approx(np.pi / 2)
    bad = tmp_path / 'bad.yaml'
    bad.write_text(good.read_text().replace('spreading', 'spread'))
    with pytest.raises(InputError, match=r"unknown keys \['spread'\]"):
        load_scenario(bad)


def test_a_scenario_file_with_yaml_aliases_is_refused_before_expanding(tmp_path) -> None:
    from wavy_triangulation.sim.scenario import load_scenario
    bomb = tmp_path / 'bomb.yaml'
    bomb.write_text('a: &a [1, 2, 3]\n' + ''.join(f'l{i}: &l{i} [*{"a" if i == 0 else f"l{i - 1}"}]\n'
                                                  for i in range(30)))
    with pytest.raises(InputError, match='anchor'):
        load_scenario(bomb)
