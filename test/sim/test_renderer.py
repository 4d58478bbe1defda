"""The renderer against closed-form projections: a checkerboard seen through a flat surface."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from wavy_triangulation.estimation.synthetic_tracks import pool_rig
from wavy_triangulation.geometry import FlatInterface, FlatPortHousing, RefractiveCamera
from wavy_triangulation.sim.ray_tracer import FlatSurface
from wavy_triangulation.sim.renderer import RenderSettings, render
from wavy_triangulation.sim.scene import PlanarTarget, Scene, bundled_texture
from wavy_triangulation.errors import ParameterError

COLS, ROWS, SQUARE_PX = 10, 8, 40
BOARD = ((np.add.outer(np.arange(ROWS * SQUARE_PX) // SQUARE_PX, np.arange(COLS * SQUARE_PX) // SQUARE_PX) % 2)
         * 0.8 + 0.1).astype(np.float32)
SIZE = (0.5, 0.4)
TARGET = PlanarTarget(center=np.array([0.0, 0.0, 1.2]), size=SIZE, texture=BOARD)


def _true_corners() -> np.ndarray:
    u = (np.arange(1, COLS) / COLS - 0.5) * SIZE[0]
    v = (np.arange(1, ROWS) / ROWS - 0.5) * SIZE[1]
    # texture rows run along v = normal x u = -y for a target facing down
    return np.array([[uu, -vv, 1.2] for vv in v for uu in u])


def _corner_errors(image: np.ndarray, expected_px: np.ndarray) -> np.ndarray:
    ok, corners = cv2.findChessboardCornersSB(image, (COLS - 1, ROWS - 1))
    assert ok, 'checkerboard not found in the rendered image'
    c = corners.reshape(-1, 2)
    return np.min(np.linalg.norm(c[:, None] - expected_px[None], axis=-1), axis=1)


def test_flat_surface_renders_the_closed_form_projection() -> None:
    cam = pool_rig()[0]
    image = render(cam, FlatSurface(), 0.0, Scene([TARGET]), RenderSettings(supersample=2, noise_sigma=0.0))
    err = _corner_errors(image, cam.project(_true_corners()).pixels)
    assert err.mean() < 0.1 and err.max() < 0.25


def test_all_indices_one_is_a_pinhole() -> None:
    lens = pool_rig()[0].lens
    cam = RefractiveCamera(lens=lens, housing=FlatPortHousing(distances=(0.01,), indices=(1.0, 1.0)),
                           R_rig_cam=np.eye(3), t_rig_cam=np.zeros(3),
                           interface=FlatInterface(normal=np.array([0.0, 0.0, 1.0]), offset=0.15, mu_near=1.0,
                                                   mu_far=1.0))
    image = render(cam, FlatSurface(), 0.0, Scene([TARGET]), RenderSettings(supersample=2, noise_sigma=0.0))
    pts = _true_corners()
    pinhole = lens.normalized_to_pixel(pts[:, :2] / pts[:, 2:3])
    err = _corner_errors(image, pinhole)
    assert err.mean() < 0.1 and err.max() < 0.25


def test_sky_dark_water_noise_and_texture() -> None:
    tilted = pool_rig(tilt_deg=35.0)[0]  # part of its image lies outside Snell's window
    scene = Scene([PlanarTarget(center=np.array([0.3, 0.0, 1.0]), size=(0.3, 0.3), texture=bundled_texture())])
    image = render(tilted, FlatSurface(), 0.0, scene, RenderSettings(supersample=1, noise_sigma=0.0))
    assert (image == round(scene.dark_water * 255)).mean() > 0.02   # the water's underside
    assert (image == round(scene.sky * 255)).mean() > 0.2           # the sky
    noisy = render(tilted, FlatSurface(), 0.0, scene, RenderSettings(supersample=1, noise_sigma=0.02),
                   rng=np.random.default_rng(0))
    assert 3.0 < np.std(noisy.astype(float) - image) < 7.0
    with pytest.raises(ParameterError, match='supersample'):
        RenderSettings(supersample=0)
