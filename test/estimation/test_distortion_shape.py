"""The distortion's variance over the image: the grid's interpolation against a brute-force bilinear
evaluation, and the online estimator's shape against residuals drawn with a known variance field."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.estimation.distortion_shape import DistortionShape
from wavy_triangulation.estimation.online_distortion import OnlineDistortion, OnlineDistortionParams

SIZE = np.array([[640.0, 480.0], [640.0, 480.0]])
SIGMA = np.array([[[36.0, 0.0], [0.0, 25.0]], [[49.0, 5.0], [5.0, 36.0]]])
DT = 1.0 / 30.0


def _brute_bilinear(grid: np.ndarray, size: np.ndarray, x: float, y: float) -> float:
    """Bilinear between cell centres by the definition: the four centres around (x, y), clamped."""
    ny, nx = grid.shape
    cx = (np.arange(nx) + 0.5) * size[0] / nx
    cy = (np.arange(ny) + 0.5) * size[1] / ny
    x, y = min(max(x, cx[0]), cx[-1]), min(max(y, cy[0]), cy[-1])
    i = min(int(np.searchsorted(cx, x, side='right')) - 1, nx - 2)
    j = min(int(np.searchsorted(cy, y, side='right')) - 1, ny - 2)
    tx = (x - cx[i]) / (cx[i + 1] - cx[i])
    ty = (y - cy[j]) / (cy[j + 1] - cy[j])
    return float((1 - ty) * ((1 - tx) * grid[j, i] + tx * grid[j, i + 1])
                 + ty * ((1 - tx) * grid[j + 1, i] + tx * grid[j + 1, i + 1]))


def test_the_ratio_is_bilinear_between_cell_centres_and_constant_beyond() -> None:
    rng = np.random.default_rng(3)
    grid = rng.uniform(0.5, 2.0, (2, 3, 4))
    shape = DistortionShape(grid, SIZE)
    px = np.column_stack([rng.uniform(-50, 690, 300), rng.uniform(-50, 530, 300)])
    got = shape.scale_at(1, px)
    want = [_brute_bilinear(grid[1], SIZE[1], x, y) for x, y in px]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    centre = np.array([[(2 + 0.5) * 160.0, (1 + 0.5) * 160.0]])
    assert shape.scale_at(0, centre)[0] == pytest.approx(grid[0, 1, 2])
    assert shape.scale_at(0, np.array([[np.nan, 3.0]]))[0] == 1.0


def test_cells_and_every_views_scales() -> None:
    shape = DistortionShape(np.arange(1.0, 25.0).reshape(2, 3, 4), SIZE)
    assert shape.cell_of(0, np.array([[0.0, 0.0], [639.0, 479.0], [170.0, 200.0], [np.nan, 1.0]])).tolist() == \
        [0, 11, 5, -1]
    px = np.array([[[80.0, 80.0], [560.0, 400.0]]])
    np.testing.assert_allclose(shape.scales(px), [[1.0, 24.0]])


def test_bad_shapes_are_refused() -> None:
    with pytest.raises(ValueError, match='ratios'):
        DistortionShape(np.zeros((2, 3, 4)), SIZE)
    with pytest.raises(ValueError, match='image_sizes'):
        DistortionShape(np.ones((2, 3, 4)), SIZE[:1])
    with pytest.raises(ValueError, match='shape_cells'):
        OnlineDistortionParams(shape_cells=(0, 3))


def _true_ratio(px: np.ndarray) -> np.ndarray:
    """A variance growing from the image centre outwards (the flat port's incidence angle): 0.6 at the centre
    to ~2 at the corners."""
    r2 = ((px[..., 0] - 320.0) / 320.0) ** 2 + ((px[..., 1] - 240.0) / 240.0) ** 2
    return 0.6 + 0.7 * r2


def _field_run(frames: int, *, outliers: float = 0.0, seed: int = 5) -> OnlineDistortion:
    rng = np.random.default_rng(seed)
    od = OnlineDistortion(SIGMA, 0.5, OnlineDistortionParams(), image_sizes=SIZE)
    n = 400
    flat = np.stack([np.column_stack([rng.uniform(0, 640, n), rng.uniform(0, 480, n)])] * 2, axis=1)  # (n, V, 2)
    root = np.sqrt(_true_ratio(flat))[..., None]
    chol = np.linalg.cholesky(SIGMA)
    prev = np.full((n, 2, 2), np.nan)
    e = np.einsum('vij,nvj->nvi', chol, rng.standard_normal((n, 2, 2)))
    for _ in range(frames):
        e = 0.5 * e + np.sqrt(0.75) * np.einsum('vij,nvj->nvi', chol, rng.standard_normal((n, 2, 2)))
        r = e * root
        bad = rng.random(n) < outliers
        r[bad] += rng.normal(0.0, 80.0, (int(bad.sum()), 2, 2))
        od.update(r, np.zeros(r.shape + (2,)), prev, DT, flat=flat)
        prev = r
    return od


def test_the_shape_follows_a_variance_that_grows_towards_the_edges() -> None:
    od = _field_run(300, outliers=0.05)
    stats = od.current
    assert stats.shape is not None
    # the truth, a ratio to the mean variance over the residuals' places
    rng = np.random.default_rng(0)
    px = np.column_stack([rng.uniform(0, 640, 4000), rng.uniform(0, 480, 4000)])
    truth = _true_ratio(px)
    mean = float(truth.mean())
    for v in range(2):
        # a cell's ratio is its mean variance (bilinear interpolation then blurs it over the neighbours)
        cells = stats.shape.cell_of(v, px)
        for c in range(12):
            inside = cells == c
            assert stats.shape.ratios[v].reshape(-1)[c] == pytest.approx(truth[inside].mean() / mean, rel=0.1)
        # Sigma_x stays the view's mean over the residuals
        np.testing.assert_allclose(stats.sigma[v], np.sqrt(np.diag(SIGMA[v]) * mean), rtol=0.06)


def test_without_places_or_with_one_cell_there_is_no_shape() -> None:
    od = OnlineDistortion(SIGMA, 0.5, OnlineDistortionParams())
    assert od.current.shape is None
    one = OnlineDistortion(SIGMA, 0.5, OnlineDistortionParams(shape_cells=(1, 1)), image_sizes=SIZE)
    assert one.current.shape is None
    shaped = OnlineDistortion(SIGMA, 0.5, OnlineDistortionParams(), image_sizes=SIZE)
    assert shaped.current.shape is not None and np.all(shaped.current.shape.ratios == 1.0)
    # a change of the shape beyond the tolerance is a change of the statistics
    later = _field_run(60).current
    assert later.differs(shaped.current, 0.03)
