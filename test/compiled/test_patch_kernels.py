"""compiled.patch_kernels against their numpy references in vision.lk_tracker: ``sample_patches`` to the bit
(``sample_patches_numpy``), ``ncc`` (``ncc_numpy``) and ``refine_to_templates`` (``_refine_to_templates_numpy``)
to float32 rounding, called directly and through the dispatchers; and all three against independent truths
(plain crops, a float64 bilinear interpolation, the correlation of affine copies, alignment back to a known point)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from wavy_triangulation import compiled
from wavy_triangulation.compiled import patch_kernels
from wavy_triangulation.vision import lk_tracker
from wavy_triangulation.vision.lk_tracker import AlignmentOperator

SIZES = (3, 11, 21)
H, W = 480, 640
kernels = pytest.mark.skipif(not compiled.enabled(),
                             reason='compiled kernels off (extension not built or WAVY_TRIANGULATION_KERNELS=numpy)')


def _image(seed: int = 0) -> np.ndarray:
    """Smoothed random grey uint8 W x H image: texture at every pixel, as a real one after the blur LK sees."""
    noise = np.random.default_rng(seed).integers(0, 256, (H, W), dtype=np.uint8)
    return cv2.GaussianBlur(noise, (0, 0), 1.5)


IMG = _image()

# centres on and across the border, far outside, non-finite in one or both coordinates
EDGE_POINTS = np.array([
    [0.0, 0.0], [W - 1.0, H - 1.0], [0.0, H - 1.0], [W - 1.0, 0.0], [-0.5, 100.25], [W - 0.5, 200.75],
    [300.3, -0.5], [123.9, H - 0.5], [-0.0, 50.0], [-3.7, -2.2], [W + 4.2, H + 0.6], [-50.0, 240.0],
    [W + 50.5, 240.0], [320.0, -60.1], [320.0, H + 60.9], [1e6, 1e6], [-1e6, 3.0], [3e9 + 0.25, 17.5],
    [np.nan, 100.0], [100.0, np.nan], [np.nan, np.nan], [np.inf, 100.0], [100.0, -np.inf],
    [-np.inf, np.inf], [np.nan, np.inf], [np.inf, np.nan],
])


def _points(seed: int, n: int = 1500) -> np.ndarray:
    """``n`` centres uniform over the image and a 30 px band around it, half of them on integer or
    half-integer pixels, then :data:`EDGE_POINTS`."""
    rng = np.random.default_rng(seed)
    pts = np.c_[rng.uniform(-30, W + 30, n), rng.uniform(-30, H + 30, n)]
    pts[: n // 4] = np.round(pts[: n // 4])
    pts[n // 4: n // 2] = np.round(pts[n // 4: n // 2]) + 0.5
    return np.r_[pts, EDGE_POINTS]


def _bits(a: np.ndarray) -> np.ndarray:
    """The bit patterns of float32 ``a`` (so -0.0 != 0.0 and NaN payloads count)."""
    assert a.dtype == np.float32
    return np.ascontiguousarray(a).view(np.uint32)


# --- sample_patches ----------------------------------------------------------------------------------

@kernels
@pytest.mark.parametrize('size', SIZES)
def test_sample_patches_kernel_equals_the_reference_bit_for_bit(size: int) -> None:
    """``patch_kernels.sample_patches`` and the ``lk_tracker.sample_patches`` dispatcher against
    ``sample_patches_numpy``: the same float32 bits at points inside, on and beyond the border, far outside
    and non-finite; the patches are all finite."""
    pts = _points(size)
    ref = lk_tracker.sample_patches_numpy(IMG, pts, size)
    assert ref.shape == (len(pts), size, size) and ref.dtype == np.float32
    direct = patch_kernels.sample_patches(IMG, pts, size)
    via = lk_tracker.sample_patches(IMG, pts, size)
    for got in (direct, via):
        assert got.shape == ref.shape and got.dtype == np.float32
        assert np.isfinite(got).all()
        bad = np.flatnonzero((_bits(got) != _bits(ref)).any(axis=(1, 2)))
        assert not len(bad), f'{len(bad)} patches differ, first at {pts[bad[:5]].tolist()}'


@kernels
def test_sample_patches_kernel_equals_the_reference_on_other_images() -> None:
    """The kernel and the reference, bit for bit, on an 8 x 8 image (the smallest the tracker accepts), a
    non-square one taller than wide, and a non-contiguous view (the dispatcher makes it contiguous)."""
    rng = np.random.default_rng(5)
    tall = cv2.GaussianBlur(rng.integers(0, 256, (300, 90), dtype=np.uint8), (0, 0), 1.0)
    for img in (IMG[100:108, 200:208].copy(), tall, IMG[::2, 1::3]):
        h, w = img.shape
        pts = np.r_[np.c_[rng.uniform(-15, w + 15, 300), rng.uniform(-15, h + 15, 300)], EDGE_POINTS]
        for size in (3, 11):
            ref = lk_tracker.sample_patches_numpy(img, pts, size)
            assert (_bits(lk_tracker.sample_patches(img, pts, size)) == _bits(ref)).all(), (img.shape, size)
            if img.flags.c_contiguous:
                assert (_bits(patch_kernels.sample_patches(img, pts, size)) == _bits(ref)).all(), (img.shape, size)


@kernels
def test_sample_patches_beyond_int64_range_equals_the_reference() -> None:
    """Finite centres beyond +-2**63 px (a diverged track; they overflowed the first, numba kernel's integer
    floor): the kernel and the dispatcher against the reference, bit for bit (the border patch)."""
    pts = np.array([[1e19, 100.0], [-1e20, 100.0], [1e300, 5.0], [100.0, 1e19], [9.3e18, -9.3e18],
                    [1.7976931348623157e308, 1.0], [-1.7976931348623157e308, 1.0]])
    ref = lk_tracker.sample_patches_numpy(IMG, pts, 3)
    for got in (patch_kernels.sample_patches(IMG, pts, 3), lk_tracker.sample_patches(IMG, pts, 3)):
        assert np.isfinite(got).all() and (_bits(got) == _bits(ref)).all()


@pytest.mark.parametrize('size', SIZES)
def test_sample_patches_of_no_points_are_empty(size: int) -> None:
    """N = 0: a (0, size, size) float32 stack from the dispatcher, the reference and the kernel."""
    pts = np.zeros((0, 2))
    calls = [lk_tracker.sample_patches, lk_tracker.sample_patches_numpy]
    if compiled.enabled():
        calls.append(patch_kernels.sample_patches)
    for call in calls:
        got = call(IMG, pts, size)
        assert got.shape == (0, size, size) and got.dtype == np.float32, call


def _samplers() -> list:
    """The dispatcher, and the kernel where it runs."""
    return [lk_tracker.sample_patches] + ([patch_kernels.sample_patches] if compiled.enabled() else [])


@pytest.mark.parametrize('size', SIZES)
def test_patches_at_integer_centres_are_the_image_crop(size: int) -> None:
    """At integer centres the patch is the plain crop ``img[y-r:y+r+1, x-r:x+r+1]``, and at integer centres
    on or beyond the border the crop of the edge-replicated image (``np.pad(mode='edge')``)."""
    r, pad = size // 2, size + 40
    rng = np.random.default_rng(10 + size)
    inside = np.c_[rng.integers(r, W - r, 200), rng.integers(r, H - r, 200)]
    border = np.c_[rng.integers(-pad + r, W + pad - r, 200), rng.integers(-pad + r, H + pad - r, 200)]
    border[:40, 0] = rng.integers(-pad + r, r, 40)          # across the left edge
    border[40:80, 1] = rng.integers(H - r, H + pad - r, 40)  # across the bottom edge
    padded = np.pad(IMG, pad, mode='edge')
    for pts in (inside, border):
        want = np.stack([padded[y - r + pad: y + r + 1 + pad, x - r + pad: x + r + 1 + pad] for x, y in pts])
        for call in _samplers():
            np.testing.assert_array_equal(call(IMG, pts.astype(np.float64), size), want.astype(np.float32))
    np.testing.assert_array_equal(lk_tracker.sample_patches(IMG, inside.astype(np.float64), size),
                                  np.stack([IMG[y - r: y + r + 1, x - r: x + r + 1] for x, y in inside]))


@pytest.mark.parametrize('size', SIZES)
def test_patches_are_the_bilinear_interpolation_with_a_replicated_border(size: int) -> None:
    """At sub-pixel centres inside and across the border, each sample is the float64 bilinear interpolation
    ``sum (1-fx|fx)(1-fy|fy) I`` of the four pixels around it in the edge-replicated image (to float32
    rounding of 0-255 values)."""
    rng = np.random.default_rng(20 + size)
    pts = np.c_[rng.uniform(-25, W + 25, 150), rng.uniform(-25, H + 25, 150)]
    pad = size + 30
    padded = np.pad(IMG, pad, mode='edge').astype(np.float64)
    off = np.arange(size) - (size - 1) / 2
    x = pts[:, 0, None, None] + off[None, None, :] + pad   # (N, 1, s) sample x in the padded image
    y = pts[:, 1, None, None] + off[None, :, None] + pad   # (N, s, 1)
    x0, y0 = np.floor(x).astype(int), np.floor(y).astype(int)
    fx, fy = x - x0, y - y0
    want = ((1 - fy) * ((1 - fx) * padded[y0, x0] + fx * padded[y0, x0 + 1])
            + fy * ((1 - fx) * padded[y0 + 1, x0] + fx * padded[y0 + 1, x0 + 1]))
    for call in _samplers():
        np.testing.assert_allclose(call(IMG, pts, size), want, rtol=0, atol=1e-4)


@pytest.mark.parametrize('size', SIZES)
def test_a_centre_non_finite_in_both_coordinates_gives_a_flat_patch(size: int) -> None:
    """A centre with both coordinates NaN or infinite (any sign) gives the flat patch of the image's
    top-left pixel (it is moved far up and left; the border is replicated)."""
    pts = np.array([[np.nan, np.nan], [np.inf, np.inf], [-np.inf, np.nan], [np.nan, -np.inf], [np.inf, -np.inf]])
    for call in _samplers():
        np.testing.assert_array_equal(call(IMG, pts, size), np.full((len(pts), size, size), IMG[0, 0], np.float32))


# --- ncc -----------------------------------------------------------------------------------------------

def _patch_pairs(size: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, s, s) float32 pairs as the tracker compares them: the same point after a small move, unrelated
    points, a patch with its gain/offset change or its negative, flat patches (one or both), near-flat ones
    (:func:`_near_flat`: either side of the flatness threshold)."""
    rng = np.random.default_rng(seed)
    n = 600
    p = np.c_[rng.uniform(0, W, n), rng.uniform(0, H, n)]
    a = lk_tracker.sample_patches_numpy(IMG, p, size)
    b = lk_tracker.sample_patches_numpy(IMG, p + rng.normal(0, 1.5, p.shape), size)
    b[100:200] = lk_tracker.sample_patches_numpy(IMG, np.c_[rng.uniform(0, W, 100), rng.uniform(0, H, 100)], size)
    b[200:250] = 0.7 * a[200:250] + 20.0
    b[250:270] = 255.0 - a[250:270]
    a[270:280] = 17.0                       # flat against textured
    b[280:290] = 200.0                      # textured against flat
    a[290:300], b[290:300] = 0.0, 255.0     # both flat
    a[300:310] = 100.0
    a[300:310, 0, 0] = 100.5                # nearly flat: one sample off by half a grey level
    a[310:330], b[310:330] = _near_flat(size)
    return a, b


def _near_flat(size: int) -> tuple[np.ndarray, np.ndarray]:
    """20 pairs of flat patches with one sample raised by ``d`` in both, ``sqrt(|a|^2 |b|^2) = d^2 (1 - 1/K)``
    (zero-mean): the first 10 at half the flatness threshold ``1e-3 K`` (NCC 0), the last 10 at twice it
    (NCC 1)."""
    k = size * size
    a = np.full((20, size, size), 120.0, np.float32)
    b = np.full((20, size, size), 60.0, np.float32)
    for rows, factor in ((slice(0, 10), 0.5), (slice(10, 20), 2.0)):
        d = np.sqrt(factor * 1e-3 * k / (1.0 - 1.0 / k))
        a[rows, size // 2, size // 3] += d
        b[rows, size // 2, size // 3] += d
    return a, b


@kernels
@pytest.mark.parametrize('size', SIZES)
def test_ncc_kernel_equals_the_reference(size: int) -> None:
    """``patch_kernels.ncc`` and the ``lk_tracker.ncc`` dispatcher against ``ncc_numpy``: float32, within
    1e-6 (sums in float64 there, in float32 here), and exactly 0 at the same (flat) pairs."""
    a, b = _patch_pairs(size, size)
    ref = lk_tracker.ncc_numpy(a, b)
    k = size * size
    direct = patch_kernels.ncc(np.ascontiguousarray(a.reshape(len(a), k)), np.ascontiguousarray(b.reshape(len(b), k)))
    via = lk_tracker.ncc(a, b)
    assert (ref[270:300] == 0).all() and (ref[310:320] == 0).all() and (ref[320:330] > 0.99).all()
    assert np.ptp(ref) > 1.5
    for got in (direct, via):
        assert got.shape == ref.shape and got.dtype == np.float32
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-6)
        np.testing.assert_array_equal(got == 0, ref == 0)


def _nccs() -> list:
    """The dispatcher on (N, s, s) stacks, and the kernel on (N, s*s) rows where it runs."""
    calls = [lk_tracker.ncc]
    if compiled.enabled():
        def direct(a: np.ndarray, b: np.ndarray) -> np.ndarray:
            k = a.shape[1] * a.shape[2]
            return patch_kernels.ncc(np.ascontiguousarray(a.reshape(len(a), k), np.float32),
                                     np.ascontiguousarray(b.reshape(len(b), k), np.float32))
        calls.append(direct)
    return calls


def test_ncc_of_no_patches_is_empty() -> None:
    """N = 0: an empty float32 array from the dispatcher, the reference and the kernel."""
    a = np.zeros((0, 11, 11), np.float32)
    for call in _nccs() + [lk_tracker.ncc_numpy]:
        got = call(a, a)
        assert got.shape == (0,) and got.dtype == np.float32


@pytest.mark.parametrize('size', SIZES)
def test_ncc_is_the_correlation_coefficient(size: int) -> None:
    """Independent truths: 1 for a patch against ``g p + o`` (g > 0), -1 against ``-g p + o``, 0 where either
    patch is flat or both are at half the flatness threshold (1 at twice it), and Pearson's r (``np.corrcoef``
    in float64) for unrelated patches."""
    rng = np.random.default_rng(30 + size)
    p = lk_tracker.sample_patches_numpy(IMG, np.c_[rng.uniform(0, W, 200), rng.uniform(0, H, 200)], size)
    q = lk_tracker.sample_patches_numpy(IMG, np.c_[rng.uniform(0, W, 200), rng.uniform(0, H, 200)], size)
    gain = rng.uniform(0.2, 5.0, (200, 1, 1)).astype(np.float32)
    offset = rng.uniform(-100, 100, (200, 1, 1)).astype(np.float32)
    flat = np.broadcast_to(rng.uniform(0, 255, (200, 1, 1)), p.shape).astype(np.float32)
    pearson = np.array([np.corrcoef(u.ravel().astype(np.float64), v.ravel().astype(np.float64))[0, 1]
                        for u, v in zip(p, q)])
    for call in _nccs():
        np.testing.assert_allclose(call(p, gain * p + offset), 1.0, rtol=0, atol=1e-5)
        np.testing.assert_allclose(call(p, -gain * p + offset), -1.0, rtol=0, atol=1e-5)
        np.testing.assert_allclose(call(p, -p), -1.0, rtol=0, atol=1e-5)
        np.testing.assert_array_equal(call(p, flat), 0.0)
        np.testing.assert_array_equal(call(flat, q), 0.0)
        near_a, near_b = _near_flat(size)
        np.testing.assert_array_equal(call(near_a, near_b)[:10], 0.0)
        np.testing.assert_allclose(call(near_a, near_b)[10:], 1.0, rtol=0, atol=1e-4)
        np.testing.assert_allclose(call(p, q), pearson, rtol=0, atol=1e-5)
        np.testing.assert_allclose(call(q, p), pearson, rtol=0, atol=1e-5)


# --- refine_to_templates -------------------------------------------------------------------------------

# (iterations, max_shift_px, tolerance_px): the defaults, one iteration, a tight tolerance with a small
# shift limit, none at all, many with a very tight tolerance
SETTINGS = ((5, 3.0, 0.05), (1, 3.0, 0.05), (10, 0.5, 0.01), (0, 3.0, 0.05), (20, 3.0, 1e-4))


def _alignment_case(size: int, seed: int) -> tuple[np.ndarray, AlignmentOperator]:
    """Start points (N, 2) up to 2.5 px off the points whose patches are the templates, those points spread
    over the image and a 20 px band around it; flat (untextured) templates, non-finite starts, starts far
    from their templates."""
    rng = np.random.default_rng(seed)
    n = 800
    true = np.c_[rng.uniform(-20, W + 20, n), rng.uniform(-20, H + 20, n)]
    templates = lk_tracker.sample_patches_numpy(IMG, true, size)
    templates[:30] = 7.0
    start = true + rng.uniform(-2.5, 2.5, true.shape)
    start[30:36, 0] = np.nan
    start[36:42, 1] = np.inf
    start[42:46] = np.nan
    start[46:50] = -np.inf
    start[50:56] = [1e6, -1e6]
    start[56:70] += rng.uniform(-8, 8, (14, 2))
    return start, AlignmentOperator.of(templates)


def _assert_same_alignment(got: tuple, ref: tuple, start: np.ndarray, atol_px: float) -> None:
    """``got`` and ``ref`` (pixels, ok, ncc): the same ok, pixels within ``atol_px`` where ok and the input
    elsewhere, the NCC within 5e-5 where ok and -1 elsewhere."""
    (p, ok, sim), (p_ref, ok_ref, sim_ref) = got, ref
    assert p.shape == start.shape and ok.dtype == np.bool_ and sim.dtype == np.float32
    np.testing.assert_array_equal(ok, ok_ref)
    np.testing.assert_allclose(p[ok], p_ref[ok], rtol=0, atol=atol_px)
    np.testing.assert_array_equal(p[~ok], start[~ok])
    np.testing.assert_allclose(sim[ok], sim_ref[ok], rtol=0, atol=5e-5)
    np.testing.assert_array_equal(sim[~ok], -1.0)


@kernels
@pytest.mark.parametrize('size', SIZES)
def test_refine_to_templates_kernel_equals_the_reference(size: int) -> None:
    """``patch_kernels.refine_to_templates`` and the ``lk_tracker.refine_to_templates`` dispatcher (given the
    templates and given their operator) against ``_refine_to_templates_numpy`` under each of
    :data:`SETTINGS`: the same ok; the pixels within 2e-5 px (1e-4 for 3 x 3 templates, whose 2 x 2 system
    amplifies float32 rounding) and the NCC within 5e-5 where ok; the input and -1 elsewhere."""
    start, op = _alignment_case(size, 40 + size)
    templates = lk_tracker.sample_patches_numpy(IMG, start, size)  # only for the dispatcher's own operator
    op_own = AlignmentOperator.of(templates)
    atol = 1e-4 if size == 3 else 2e-5
    converged = 0
    for iterations, max_shift, tol in SETTINGS:
        ref = lk_tracker._refine_to_templates_numpy(IMG, start, op, iterations, max_shift, tol)
        converged += ref[1].sum()
        direct = patch_kernels.refine_to_templates(IMG, start, op.standardised, op.steps, op.textured, iterations,
                                                   max_shift, tol)
        via = lk_tracker.refine_to_templates(IMG, start, op, iterations=iterations, max_shift_px=max_shift,
                                             tolerance_px=tol)
        for got in (direct, via):
            _assert_same_alignment(got, ref, start, atol)
        if iterations == 5:
            own = lk_tracker._refine_to_templates_numpy(IMG, start, op_own, iterations, max_shift, tol)
            _assert_same_alignment(lk_tracker.refine_to_templates(IMG, start, templates), own, start, atol)
    assert converged > 100  # the comparison is not only of failures


def test_refine_to_templates_of_no_points_is_empty() -> None:
    """N = 0: (0, 2) pixels, (0,) ok and (0,) float32 NCC from the dispatcher, the reference and the kernel."""
    start, op = np.zeros((0, 2)), AlignmentOperator.of(np.zeros((0, 11, 11), np.float32))
    outs = [lk_tracker.refine_to_templates(IMG, start, op),
            lk_tracker._refine_to_templates_numpy(IMG, start, op, 5, 3.0, 0.05)]
    if compiled.enabled():
        outs.append(patch_kernels.refine_to_templates(IMG, start, op.standardised, op.steps, op.textured, 5, 3.0,
                                                      0.05))
    for p, ok, sim in outs:
        assert p.shape == (0, 2) and ok.shape == (0,) and sim.shape == (0,) and sim.dtype == np.float32


def _refiners() -> list:
    """The dispatcher, and the kernel where it runs, as ``f(image, start, operator, **settings)``."""
    calls = [lambda img, start, op, **kw: lk_tracker.refine_to_templates(img, start, op, **kw)]
    if compiled.enabled():
        def direct(img, start, op, iterations=5, max_shift_px=3.0, tolerance_px=0.05):
            return patch_kernels.refine_to_templates(img, np.ascontiguousarray(start), op.standardised, op.steps,
                                                     op.textured, iterations, max_shift_px, tolerance_px)
        calls.append(direct)
    return calls


@pytest.mark.parametrize('size', (11, 21))
def test_alignment_returns_to_the_point_its_template_was_taken_at(size: int) -> None:
    """Templates taken from the image at sub-pixel points: started 1 px off (along x, along y, diagonally),
    the alignment converges back to within 0.05 px of each point, reports ok and an NCC above 0.99. A flat
    template, a non-finite start and a converged point beyond ``max_shift_px`` are not ok, keep the input
    and get -1."""
    rng = np.random.default_rng(50 + size)
    true = np.c_[rng.uniform(30, W - 30, 150), rng.uniform(30, H - 30, 150)]
    op = AlignmentOperator.of(lk_tracker.sample_patches_numpy(IMG, true, size))
    flat = AlignmentOperator.of(np.full((2, size, size), 90.0, np.float32))
    for call in _refiners():
        for off in ((1.0, 0.0), (0.0, -1.0), (-0.6, 0.8)):
            p, ok, sim = call(IMG, true + off, op)
            assert ok.all(), (off, np.flatnonzero(~ok))
            assert np.hypot(*(p - true).T).max() < 0.05, off
            assert sim.min() > 0.99, off
        p, ok, sim = call(IMG, true + (1.5, -1.5), op, max_shift_px=1.0)
        assert not ok.any() and (p == true + (1.5, -1.5)).all() and (sim == -1).all()
        start = np.array([[np.nan, 100.0], [200.0, np.inf]])
        p, ok, sim = call(IMG, start, op.take(np.array([0, 1])))
        assert not ok.any() and np.array_equal(p, start, equal_nan=True) and (sim == -1).all()
        p, ok, sim = call(IMG, true[:2] + 1.0, flat)
        assert not flat.textured.any() and not ok.any() and (p == true[:2] + 1.0).all() and (sim == -1).all()
