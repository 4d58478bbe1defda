"""compiled.shape_kernels.scale_at against its reference DistortionShape.scale_at_numpy (the same float64 bits),
directly and through the ``DistortionShape.scale_at`` dispatcher; and against the grid itself (the ratios at the
cell centres, constant beyond the outermost, bilinear fields reproduced exactly)."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation import compiled
from wavy_triangulation.compiled import shape_kernels
from wavy_triangulation.estimation.distortion_shape import SHAPE_CELLS, DistortionShape

kernels = pytest.mark.skipif(not compiled.enabled(),
                             reason='compiled kernels off (extension not built or WAVY_TRIANGULATION_KERNELS=numpy)')
# (nx, ny): the parameter file's grid, single rows and columns, the smallest 2-D one, a finer one
CELLS = (SHAPE_CELLS, (1, 3), (5, 1), (2, 2), (7, 5))
SIZES = np.array([[640.0, 480.0], [1280.0, 720.0], [641.5, 479.0]])


def _shape(cells: tuple[int, int], seed: int) -> DistortionShape:
    nx, ny = cells
    return DistortionShape(np.random.default_rng(seed).uniform(0.5, 2.0, (len(SIZES), ny, nx)), SIZES)


def _pixels(shape: DistortionShape, view: int, seed: int) -> np.ndarray:
    """Pixels over the view and 100 px around it, the cell centres and cell edges, the image corners, and
    non-finite or huge coordinates."""
    rng = np.random.default_rng(seed)
    w, h = shape.image_sizes[view]
    nx, ny = shape.cells
    cx, cy = (np.arange(nx) + 0.5) * w / nx, (np.arange(ny) + 0.5) * h / ny
    ex, ey = np.arange(nx + 1) * w / nx, np.arange(ny + 1) * h / ny
    grid = lambda xs, ys: np.stack(np.meshgrid(xs, ys), axis=-1).reshape(-1, 2)  # noqa: E731
    special = np.array([[0.0, 0.0], [w, h], [-0.0, h], [w, -0.0], [np.nan, 10.0], [10.0, np.nan], [np.nan, np.nan],
                        [np.inf, 10.0], [10.0, -np.inf], [np.inf, np.nan], [1e300, 5.0], [-1e300, 1e300],
                        [1.7976931348623157e308, -1.7976931348623157e308]])
    return np.r_[np.c_[rng.uniform(-100, w + 100, 3000), rng.uniform(-100, h + 100, 3000)],
                 grid(cx, cy), grid(ex, ey), special]


def _bits(a: np.ndarray) -> np.ndarray:
    assert a.dtype == np.float64
    return np.ascontiguousarray(a).view(np.uint64)


@kernels
@pytest.mark.parametrize('cells', CELLS)
def test_the_kernel_equals_the_reference_bit_for_bit(cells: tuple[int, int]) -> None:
    """``shape_kernels.scale_at`` and ``DistortionShape.scale_at`` against ``scale_at_numpy``, every view: the
    same float64 bits at pixels inside, beyond, on cell centres and edges, and non-finite."""
    shape = _shape(cells, sum(cells))
    for view in range(len(SIZES)):
        px = _pixels(shape, view, view)
        ref = shape.scale_at_numpy(view, px)
        w, h = shape.image_sizes[view]
        direct = shape_kernels.scale_at(np.ascontiguousarray(shape.ratios[view]), float(w), float(h), px)
        via = shape.scale_at(view, px)
        for got in (direct, via):
            assert got.shape == ref.shape and got.dtype == np.float64
            bad = np.flatnonzero(_bits(got) != _bits(ref))
            assert not len(bad), f'{cells} view {view}: {len(bad)} differ, first at {px[bad[:5]].tolist()}'


def test_no_pixels_give_no_ratios() -> None:
    """N = 0: an empty float64 array from the dispatcher, the reference and the kernel."""
    shape = _shape(SHAPE_CELLS, 1)
    px = np.zeros((0, 2))
    outs = [shape.scale_at(0, px), shape.scale_at_numpy(0, px)]
    if compiled.enabled():
        outs.append(shape_kernels.scale_at(np.ascontiguousarray(shape.ratios[0]), 640.0, 480.0, px))
    for got in outs:
        assert got.shape == (0,) and got.dtype == np.float64


def test_a_single_cell_grid_is_its_ratio_everywhere() -> None:
    """A 1 x 1 grid (the dispatcher runs the reference): its ratio at every finite pixel."""
    shape = DistortionShape(np.array([[[1.3]]]), np.array([[640.0, 480.0]]))
    px = np.array([[0.0, 0.0], [320.0, 240.0], [-50.0, 900.0], [1e300, 1.0]])
    np.testing.assert_array_equal(shape.scale_at(0, px), 1.3)
    np.testing.assert_array_equal(shape.scale_at(0, px), shape.scale_at_numpy(0, px))


def _scalers(shape: DistortionShape, view: int) -> list:
    """The dispatcher, and the kernel where it runs, as ``f(pixels)``."""
    calls = [lambda px: shape.scale_at(view, px)]
    if compiled.enabled():
        w, h = shape.image_sizes[view]
        grid = np.ascontiguousarray(shape.ratios[view])
        calls.append(lambda px: shape_kernels.scale_at(grid, float(w), float(h), np.ascontiguousarray(px, np.float64)))
    return calls


@pytest.mark.parametrize('cells', CELLS)
def test_the_ratio_is_the_grid_at_cell_centres_and_constant_beyond(cells: tuple[int, int]) -> None:
    """At each cell centre ``((i + 1/2) w/nx, (j + 1/2) h/ny)`` the grid's ratio (to 1e-12); halfway between
    two neighbouring centres their mean; beyond the outermost centres the value at the nearest centre line,
    the same for every pixel out there, and the corner cell's ratio exactly beyond two edges; 1 at a pixel
    with a non-finite coordinate."""
    shape = _shape(cells, 3 + sum(cells))
    nx, ny = cells
    for view in range(len(SIZES)):
        g = shape.ratios[view]
        w, h = shape.image_sizes[view]
        cx, cy = (np.arange(nx) + 0.5) * w / nx, (np.arange(ny) + 0.5) * h / ny
        centres = np.stack(np.meshgrid(cx, cy), axis=-1).reshape(-1, 2)
        mid_x = np.stack(np.meshgrid((cx[:-1] + cx[1:]) / 2, cy), axis=-1).reshape(-1, 2)
        rng = np.random.default_rng(view)
        far = rng.uniform(0, 500, 20)
        for f in _scalers(shape, view):
            np.testing.assert_allclose(f(centres), g.ravel(), rtol=1e-12, atol=0)
            np.testing.assert_allclose(f(mid_x), ((g[:, :-1] + g[:, 1:]) / 2).ravel(), rtol=1e-12, atol=0)
            for j, y in enumerate(cy):
                left = f(np.c_[cx[0] - far, np.full(20, y)])
                right = f(np.c_[cx[-1] + far, np.full(20, y)])
                assert (left == left[0]).all() and (right == right[0]).all()
                np.testing.assert_allclose(left[0], g[j, 0], rtol=1e-12)
                np.testing.assert_allclose(right[0], g[j, -1], rtol=1e-12)
            for i, x in enumerate(cx):
                above = f(np.c_[np.full(20, x), cy[0] - far])
                below = f(np.c_[np.full(20, x), cy[-1] + far])
                assert (above == above[0]).all() and (below == below[0]).all()
                np.testing.assert_allclose(above[0], g[0, i], rtol=1e-12)
                np.testing.assert_allclose(below[0], g[-1, i], rtol=1e-12)
            out = 1e4 + far[:4]
            np.testing.assert_array_equal(f(np.c_[-out, -out]), g[0, 0])
            np.testing.assert_array_equal(f(np.c_[w + out, -out]), g[0, -1])
            np.testing.assert_array_equal(f(np.c_[-out, h + out]), g[-1, 0])
            np.testing.assert_array_equal(f(np.c_[w + out, h + out]), g[-1, -1])
            bad = np.array([[np.nan, 10.0], [10.0, np.nan], [np.nan, np.nan], [np.inf, 1.0], [1.0, -np.inf]])
            np.testing.assert_array_equal(f(bad), 1.0)


@pytest.mark.parametrize('cells', CELLS)
def test_a_bilinear_field_on_the_grid_is_reproduced_exactly_between_centres(cells: tuple[int, int]) -> None:
    """A grid sampled from ``1 + 0.1 u + 0.05 v + 0.02 u v`` (``u, v`` in cell units from the first centre):
    bilinear interpolation returns that function (to 1e-12) at any pixel between the outermost centres."""
    nx, ny = cells
    u, v = np.meshgrid(np.arange(nx, dtype=float), np.arange(ny, dtype=float))
    ratio = lambda u, v: 1.0 + 0.1 * u + 0.05 * v + 0.02 * u * v  # noqa: E731
    shape = DistortionShape(np.tile(ratio(u, v), (len(SIZES), 1, 1)), SIZES)
    rng = np.random.default_rng(60 + sum(cells))
    for view in range(len(SIZES)):
        w, h = shape.image_sizes[view]
        su, sv = rng.uniform(0, nx - 1, 500), rng.uniform(0, ny - 1, 500)
        px = np.c_[(su + 0.5) * w / nx, (sv + 0.5) * h / ny]
        for f in _scalers(shape, view):
            np.testing.assert_allclose(f(px), ratio(su, sv), rtol=1e-12, atol=0)
