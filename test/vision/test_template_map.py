"""A template shown through the local image map of a turned rig: against a brute-force projection of the
point's neighbourhood, OpenCV's affine warp and the simulator's rendering of the turned views."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from wavy_triangulation.sim.renderer import render
from wavy_triangulation.sim.scenario import load_scenario, sample_points, scaled, scenario_from_spec
from wavy_triangulation.vision.lk_tracker import extract_templates, ncc
from wavy_triangulation.vision.template_map import image_map, mapped, template_view, usable

STEP_M = 1e-4


def _jacobians(camera, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flat pixels (N, 2), central-difference Jacobians (N, 2, 3) and visibility (N,) of ``points``."""
    proj = camera.project(points)
    jac = np.stack([(camera.project(points + STEP_M * e).pixels - camera.project(points - STEP_M * e).pixels)
                    / (2 * STEP_M) for e in np.eye(3)], axis=-1)
    return proj.pixels, jac, proj.valid


@pytest.fixture(scope='module')
def turned() -> tuple:
    """The drift scene's rig over flat water, yawing 10 deg/s with no translation: frames 0 and 75 (25 deg)."""
    spec = dict(load_scenario('drift').spec)
    spec['waves'] = {'mode': 'flat'}
    spec['rig'] = {**spec['rig'], 'motion': {'kind': 'drift', 'forward_mps': 0.0, 'sideways_mps': 0.0,
                                             'yaw_rate_dps': 10.0, 'roll_deg': 0.0}}
    sc = scaled(scenario_from_spec(spec), 0.5)
    frames = (0, 75)
    cams = [sc.frame_cameras(k)[0] for k in frames]
    images = [render(c, sc.surface, sc.frame_time(k), sc.scene) for c, k in zip(cams, frames)]
    return sc, cams, images


def _map(cams: list, points: np.ndarray, ref_points: np.ndarray | None = None,
         now_points: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``A`` (N, 2, 2) from ``cams[0]`` to ``cams[1]`` with the reference view taken at ``ref_points`` and the
    current Jacobian at ``now_points`` (default: the true points), and where both views see the point."""
    ref = points if ref_points is None else ref_points
    now = points if now_points is None else now_points
    _, j0, ok0 = _jacobians(cams[0], ref)
    _, j1, ok1 = _jacobians(cams[1], now)
    view = template_view(j0, ref, cams[0].t_rig_cam)
    return image_map(j1, now, view), ok0 & ok1


def _along_ray(camera, points: np.ndarray, factor: float) -> np.ndarray:
    """``points`` moved along the lines from ``camera``'s centre, their distance times ``factor``."""
    return camera.t_rig_cam + factor * (points - camera.t_rig_cam)


def test_the_map_is_the_least_squares_map_of_the_projected_neighbourhood(turned: tuple) -> None:
    """Brute force: points on a 2 cm disc across the reference ray, projected through both cameras; the
    affine fit from their reference offsets to their offsets in the turned view is ``A``. With the point's
    range 10 % off in the reference view's estimate and 5 % off the other way now, ``A`` stays close (the
    flat port makes J fall a little faster than 1 / range off the axis, most at the image's edge, 75 deg
    in air); the two Jacobians taken at the two estimates would be off by their ratio, 1.1 / 0.95."""
    sc, cams, _ = turned
    pts = sample_points(sc, 4)
    px0, j0, ok0 = _jacobians(cams[0], pts)
    px1, j1, ok1 = _jacobians(cams[1], pts)
    a, keep = _map(cams, pts)
    assert keep.sum() >= 20
    a = a[keep]
    off, _ = _map(cams, pts, _along_ray(cams[0], pts, 1.1), _along_ray(cams[1], pts, 0.95))
    naive = np.einsum('nik,nkj->nij', _jacobians(cams[1], _along_ray(cams[1], pts, 0.95))[1],
                      np.linalg.pinv(_jacobians(cams[0], _along_ray(cams[0], pts, 1.1))[1]))
    gap = np.abs(off[keep] - a).max(axis=(1, 2))
    assert np.median(gap) < 0.02 and gap.max() < 0.1, np.percentile(gap, [50, 100])
    assert np.median(np.abs(naive[keep] - a).max(axis=(1, 2))) > 0.1
    angle = np.degrees(np.arctan2(a[:, 1, 0], a[:, 0, 0]))
    assert np.all(np.abs(np.abs(angle) - 25.0) < 3.0)  # the yaw turns the neighbourhood by about as much
    rng = np.random.default_rng(0)
    for k, x in enumerate(pts[keep]):
        basis = np.linalg.svd(j0[keep][k])[2][:2]  # the row space of J_ref: across the ray
        d = 0.002 * rng.normal(size=(40, 2)) @ basis
        u0 = cams[0].project(x + d).pixels - px0[keep][k]
        u1 = cams[1].project(x + d).pixels - px1[keep][k]
        fit = np.linalg.lstsq(u0, u1, rcond=None)[0].T
        assert np.allclose(a[k], fit, atol=0.01), (a[k], fit)


def test_mapped_is_the_affine_warp_about_the_centre() -> None:
    rng = np.random.default_rng(1)
    s = 15
    tpl = cv2.GaussianBlur(rng.random((s, s)).astype(np.float32), (0, 0), 1.5)[None].repeat(3, axis=0)
    maps = np.stack([np.eye(2), [[np.cos(0.4), -np.sin(0.4)], [np.sin(0.4), np.cos(0.4)]], [[1.2, 0.1], [0.0, 0.9]]])
    out = mapped(tpl, maps)
    assert np.array_equal(out[0], tpl[0])
    c = (s - 1) / 2
    for k in (1, 2):
        m = np.hstack([maps[k], (np.array([c, c]) - maps[k] @ [c, c])[:, None]])
        ref = cv2.warpAffine(tpl[k], m, (s, s), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        assert np.abs(out[k] - ref)[2:-2, 2:-2].max() < 1e-4
    with pytest.raises(ValueError, match='maps'):
        mapped(tpl, maps[:2])
    with pytest.raises(ValueError, match='templates'):
        mapped(tpl[0], maps[:1])


def test_an_unprojected_point_has_no_map() -> None:
    j = np.array([[[400.0, 0.0, 10.0], [0.0, 400.0, 5.0]], [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]],
                  [[np.nan, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    assert usable(j).tolist() == [True, False, False]
    x, c = np.array([0.1, 0.2, 2.0]), np.zeros(3)
    view = template_view(j, x, c)
    assert np.isfinite(view[0]).all() and np.isnan(view[1:]).all()
    a = image_map(j, x, view[[0, 0, 0]])
    assert np.allclose(a[0], np.eye(2)) and np.isnan(a[1:]).all()
    assert np.isnan(image_map(j[[0]], x, view[[1]])).all()  # a view not known
    with pytest.raises(ValueError, match='shape'):
        usable(np.zeros((2, 3, 2)))


def test_the_shown_template_matches_the_turned_view_the_birth_one_does_not(turned: tuple) -> None:
    """The simulator's images before and after the turn: a template from frame 0 shown through the map
    matches the point's patch in the turned image; the template as it was does not."""
    sc, cams, images = turned
    pts = sample_points(sc, 6)
    px0, j0, ok0 = _jacobians(cams[0], pts)
    px1, j1, ok1 = _jacobians(cams[1], pts)
    w, h = cams[0].lens.width, cams[0].lens.height
    inside = ((px0 > 12) & (px0 < [w - 12, h - 12])).all(1) & ((px1 > 12) & (px1 < [w - 12, h - 12])).all(1)
    keep = ok0 & ok1 & inside
    assert keep.sum() >= 30
    tpl = extract_templates(images[0], px0[keep], 15)
    truth = extract_templates(images[1], px1[keep], 15)
    shown = mapped(tpl, image_map(j1[keep], pts[keep], template_view(j0[keep], pts[keep], cams[0].t_rig_cam)))
    before, after = ncc(tpl, truth), ncc(shown, truth)
    assert np.median(after) >= 0.9 and (after >= 0.6).mean() >= 0.95, np.percentile(after, [5, 50])
    assert np.median(before) < 0.65, np.median(before)  # the turn alone (25 deg) loses a birth template
