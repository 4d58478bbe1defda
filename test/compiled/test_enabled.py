"""compiled.enabled() and WAVY_TRIANGULATION_KERNELS, each in a fresh interpreter (the switch is read at
import): with ``numpy``, or without the built extension, the kernels are off and every dispatcher returns
exactly what its numpy reference does, without calling a kernel; otherwise they are on where the extension is
built."""
from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from wavy_triangulation.compiled import ENV

# Makes ``import wavy_triangulation.compiled.native`` fail, as on an install without a C compiler.
NOT_BUILT = textwrap.dedent('''
    import importlib.abc
    import sys

    class NotBuilt(importlib.abc.MetaPathFinder):
        def find_spec(self, name, path=None, target=None):
            if name == 'wavy_triangulation.compiled.native':
                raise ImportError('not built')
            return None

    sys.meta_path.insert(0, NotBuilt())
''')

# Run with the kernels off: the extension and every function of every kernel module raise if called, and each
# dispatcher's result must equal its reference's exactly (they are then the same code path).
REFERENCE_RUN = textwrap.dedent('''
    import importlib
    import pkgutil

    import cv2
    import numpy as np
    from wavy_triangulation import compiled
    from wavy_triangulation.estimation import shared_distortion as sd
    from wavy_triangulation.estimation.distortion_shape import DistortionShape
    from wavy_triangulation.vision import lk_tracker as lk

    assert compiled.enabled() is False

    class Refuse:
        def __getattr__(self, name):
            raise AssertionError(f'the extension ran ({name}) with the kernels off')

    def refuse(*args, **kwargs):
        raise AssertionError('a kernel ran with the kernels off')

    compiled._ext = Refuse()
    refused = 0
    for info in pkgutil.iter_modules(compiled.__path__):  # every function of every kernel module
        if info.name.startswith('_') or info.name == 'native':  # the extension itself is refused above
            continue
        module = importlib.import_module('wavy_triangulation.compiled.' + info.name)
        for name, obj in list(vars(module).items()):
            if callable(obj) and getattr(obj, '__module__', None) == module.__name__:
                setattr(module, name, refuse)
                refused += 1
    assert refused >= 9, refused

    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur(rng.integers(0, 256, (480, 640), dtype=np.uint8), (0, 0), 1.5)
    pts = np.r_[np.c_[rng.uniform(-20, 660, 300), rng.uniform(-20, 500, 300)], [[np.nan, 3.0], [np.inf, np.nan]]]
    p = lk.sample_patches(img, pts, 11)
    ref = lk.sample_patches_numpy(img, pts, 11)
    assert p.dtype == ref.dtype == np.float32 and (p.view(np.uint32) == ref.view(np.uint32)).all()
    q = lk.sample_patches_numpy(img, pts + rng.normal(0, 1, pts.shape), 11)
    assert np.array_equal(lk.ncc(p, q), lk.ncc_numpy(p, q))

    op = lk.AlignmentOperator.of(p)
    start = pts + rng.uniform(-1.5, 1.5, pts.shape)
    got = lk.refine_to_templates(img, start, op)
    want = lk._refine_to_templates_numpy(img, start, op, 5, 3.0, 0.05)
    assert got[1].sum() > 100
    for a, b in zip(got, want):
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=True)

    anchors = np.c_[rng.uniform(0, 640, 80), rng.uniform(0, 480, 80)]
    res = 2.0 + 0.01 * (anchors - 320.0) + rng.normal(0, 1, (80, 2))
    res[:5] += 50.0
    for n in (8, 80):
        f = sd.fit_affine(anchors[:n], res[:n], sd.SharedDistortionParams())
        g = sd.fit_affine_numpy(anchors[:n], res[:n], sd.SharedDistortionParams())
        for name in ('coef', 'centre', 'leverage', 'weights', 'sigma'):
            assert np.array_equal(getattr(f, name), getattr(g, name)), name

    shape = DistortionShape(rng.uniform(0.5, 2.0, (1, 3, 4)), np.array([[640.0, 480.0]]))
    px = np.r_[np.c_[rng.uniform(-50, 690, 300), rng.uniform(-50, 530, 300)], [[np.nan, 1.0]]]
    assert np.array_equal(shape.scale_at(0, px), shape.scale_at_numpy(0, px))

    from wavy_triangulation.vision import frame_check as fc
    assert fc.grey_statistics(img, fc.FrameCheckParams()) == fc.grey_statistics_numpy(img, fc.FrameCheckParams())

    # the accumulators' kernels (mixture form, shift steps, a moving rig's slot terms): their numpy paths run
    from wavy_triangulation.estimation import DistortionModel
    from wavy_triangulation.estimation.synthetic_tracks import make_tracks, pool_rig, random_points
    from wavy_triangulation.estimation.track_accumulator import AccumulatorConfig, TrackAccumulator
    from wavy_triangulation.estimation.world_accumulator import WorldTrackAccumulator
    cams, mix = pool_rig(), [DistortionModel.isotropic(5.0, kind='mixture')] * 2
    pts = random_points(np.random.default_rng(0), cams, 20)
    tracks = make_tracks(np.random.default_rng(0), cams, pts, 6, mix)
    config = AccumulatorConfig(correct_correlation=False, window=4)
    acc, world = TrackAccumulator(cams, mix, config), WorldTrackAccumulator(cams, mix, config)
    ids = np.arange(20)
    for f in range(6):
        acc.add_shifts(ids, rng.normal(0, 1, (20, 2, 2)), np.ones((20, 2), bool))
        batch = acc.update(ids, tracks.pixels[:, f])
        world.set_cameras(cams)
        world.update(ids, tracks.pixels[:, f], starts=pts if f == 0 else None)
    assert np.isfinite(batch.points).all()
    rows = acc._rows_of(ids, create=False)
    ring = acc._state.ring[rows]
    a, b = acc._mixture_stats(rows, ring, None), acc._mixture_stats_numpy(rows, ring, None)
    assert all(np.array_equal(getattr(a, k), getattr(b, k)) for k in 'A b c n'.split())
    print('reference ok')
''')

ENABLED = 'from wavy_triangulation import compiled; print(compiled.enabled())'
IF_BUILT = textwrap.dedent('''
    try:
        import wavy_triangulation.compiled.native  # noqa: F401
    except ImportError:
        print('not built')
    else:
        from wavy_triangulation import compiled
        print(compiled.enabled())
''')


def _python(code: str, value: str | None) -> str:
    """stdout of ``code`` in a fresh interpreter with ``WAVY_TRIANGULATION_KERNELS`` = ``value`` (None: unset)."""
    env = {k: v for k, v in os.environ.items() if k != ENV}
    if value is not None:
        env[ENV] = value
    run = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    return run.stdout.strip()


def test_numpy_turns_the_kernels_off_and_the_dispatchers_run_the_references() -> None:
    """``WAVY_TRIANGULATION_KERNELS=numpy``: ``enabled()`` is False; sample_patches, ncc, refine_to_templates,
    fit_affine, DistortionShape.scale_at, grey_statistics and the accumulators' mixture form give exactly
    their references' results, and the accumulators (shift steps, a moving rig's slot terms) run, without the
    extension or any function of any ``compiled`` module being called (each is replaced by one that raises)."""
    assert _python(REFERENCE_RUN, 'numpy') == 'reference ok'


def test_without_the_extension_the_references_run() -> None:
    """The extension not built (its import fails): ``enabled()`` is False with the variable unset,
    ``extension()`` raises RuntimeError, and the dispatchers give their references' results as above."""
    check = NOT_BUILT + textwrap.dedent('''
        from wavy_triangulation import compiled
        try:
            compiled.extension()
        except RuntimeError:
            pass
        else:
            raise AssertionError('extension() without the extension')
    ''') + REFERENCE_RUN
    assert _python(check, None) == 'reference ok'


@pytest.mark.parametrize('value', [' NumPy ', 'NUMPY'])
def test_the_switch_ignores_case_and_surrounding_space(value: str) -> None:
    """``WAVY_TRIANGULATION_KERNELS`` is compared stripped and case-folded: these too turn the kernels off."""
    assert _python(ENABLED, value) == 'False'


@pytest.mark.parametrize('value', [None, '', 'c', 'auto'])
def test_the_kernels_run_where_the_extension_is_built(value: str | None) -> None:
    """``WAVY_TRIANGULATION_KERNELS`` unset, empty or anything but ``numpy``: ``enabled()`` is True (where the
    extension is built)."""
    out = _python(IF_BUILT, value)
    if out == 'not built':
        pytest.skip('wavy_triangulation.compiled.native is not built (pip install -e . builds it)')
    assert out == 'True'


# Puts an extension of another ABI (an in-place build from an older source) in place of the built one.
OLD_BUILD = textwrap.dedent('''
    import sys
    import types
    import warnings

    old = types.ModuleType('wavy_triangulation.compiled.native')
    old.ABI = 1
    sys.modules['wavy_triangulation.compiled.native'] = old
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always')
        from wavy_triangulation import compiled
    print(compiled.enabled(), [str(w.message) for w in caught if w.category is RuntimeWarning])
''')


def test_an_extension_built_from_an_older_source_is_not_called() -> None:
    """An extension whose ``ABI`` is not the wrappers' (its functions may take other arguments): one
    RuntimeWarning saying to rebuild, and the references run."""
    out = _python(OLD_BUILD, None)
    assert out.startswith('False ['), out
    assert 'built from an older source' in out and 'pip install -e .' in out
