"""The front end on a rig that turns: with the points' Jacobians given to ``FrontEnd.move``, a track's birth
template is shown turned with the view and the track lives; without them, the turn alone loses it.

The views are a texture turned about the image centre by 3 deg a frame (45 deg over the run), the
Jacobians those of a camera turned alike, ``J_t = R(theta_t) J_0``: the truth is the turned pixel."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from wavy_triangulation.bag.stereo_frames import stereo_frames
from wavy_triangulation.estimation.distortion_model import DistortionModel
from wavy_triangulation.settings.settings import load_settings
from wavy_triangulation.vision.front_end import FrontEnd, FrontEndParams

REPO = Path(__file__).resolve().parents[2]
FRAMES = 15
STEP_DEG = 3.0


@pytest.fixture(scope='module')
def cameras() -> list:
    rig = load_settings(REPO / 'config' / 'pool_rig.yaml').rig
    frame = next(iter(stereo_frames(REPO / 'bags' / 'pool', rig)))
    cams = rig.build_cameras(frame.lenses, surface_height=frame.surface_height)
    return [cams['left'], cams['right']]


def _rotation(deg: float) -> np.ndarray:
    a = np.radians(deg)
    return np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])


def _run(cameras: list, jacobians: bool) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """Seeded tracks followed through the turning views: (alive ids, their pixel errors, loss reasons)."""
    rng = np.random.default_rng(3)
    h, w = 480, 640  # the pool cameras'
    texture = cv2.GaussianBlur((255 * rng.random((h, w))).astype(np.float32), (0, 0), 2.0)
    texture = cv2.normalize(texture, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    centre = np.array([(w - 1) / 2, (h - 1) / 2])
    grid = np.stack(np.meshgrid(np.arange(-140, 141, 28.0), np.arange(-140, 141, 28.0)), -1).reshape(-1, 2)
    start = centre + grid[np.linalg.norm(grid, axis=1) <= 150]
    j0 = np.array([[400.0, 0.0, -60.0], [0.0, 400.0, -40.0]])
    params = FrontEndParams(spawn_every=10_000, respawn_below=0.0, rescue=False)
    fe = FrontEnd(cameras, [DistortionModel(covariance=np.diag([1.0, 1.0]))] * 2, params)
    images = [texture, texture]
    ids = fe.add_tracks(images, np.stack([start, start], axis=1), np.tile([0.0, 0.0, 2.0], (len(start), 1)))
    lost: dict[str, int] = {}
    truth = start
    for k in range(1, FRAMES + 1):
        rot = _rotation(STEP_DEG * k)
        m = cv2.getRotationMatrix2D((float(centre[0]), float(centre[1])), -STEP_DEG * k, 1.0)  # image y is down
        turned = cv2.warpAffine(texture, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
        truth = centre + (start - centre) @ rot.T
        alive = np.isin(ids, fe.ids)
        flat = np.repeat(truth[alive][:, None], 2, axis=1)
        fe.set_estimates(fe.ids, np.tile([0.0, 0.0, 2.0], (len(fe.ids), 1)), flat)
        jac = np.broadcast_to(rot @ j0, (len(fe.ids), 2, 2, 3)) if jacobians else None
        fe.move(cameras, flat, jac)
        out = fe.process([turned, turned])
        for r in out.lost_reasons:
            lost[r] = lost.get(r, 0) + 1
    rows = np.isin(ids, fe.ids)
    err = np.linalg.norm(fe.pixels[:, 0] - truth[rows], axis=1)
    return fe.ids, err, lost


def test_a_turning_rig_keeps_its_tracks_when_their_templates_turn_with_it(cameras: list) -> None:
    ids, err, lost = _run(cameras, jacobians=True)
    ids_fixed, _, lost_fixed = _run(cameras, jacobians=False)
    seeded = len(ids) + sum(lost.values())
    assert seeded >= 80
    assert len(ids) >= 0.95 * seeded, lost
    assert np.median(err) < 0.3 and err.max() < 1.5  # on their turned points (up to 115 px from where they began)
    assert len(ids_fixed) < 0.5 * seeded and lost_fixed.get('appearance', 0) > 0.4 * seeded, lost_fixed
