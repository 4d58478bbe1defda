"""Compiled hot paths: a small C extension (``native.c``, built by ``setup.py``) beside the numpy reference
each function replaces.

The frame loop spends most of its CPU in numpy calls on a few hundred rows each, where the call
overhead, not the arithmetic, is the cost, and every one of them holds the GIL: the view threads'
patch work and the frame thread's estimation take turns instead of running side by side
(issue 18's profile). A kernel here does one such step in a single C loop with the GIL released.

The modules here (``patch_kernels``, ``affine_kernels``, ...) are thin wrappers: they check and lay out
the arrays and call the extension. Each kernel's numpy reference stays in the module that uses it (named
in the wrapper's docstring) and is tested against it (``test/compiled/``). :func:`enabled` says which one
runs: the kernels when the extension was built (it is optional: without a C compiler the package installs
and runs the references), unless ``WAVY_TRIANGULATION_KERNELS=numpy`` asks for the references (a user
checking a result). Why C and not numba: no JIT, so no start-up cost (numba's set-up took 0.7 s a process,
a first compile 13 s, on a 1 s bag more than the kernels save) and no 40 MB dependency; the loops are
plain arithmetic.
"""
from __future__ import annotations

import os
from types import ModuleType

ENV = 'WAVY_TRIANGULATION_KERNELS'
ABI = 2  # native.c's KERNELS_ABI: the functions' arguments as the wrappers here pass them

try:
    from . import native as _ext
except ImportError:  # not built (no compiler at install): the numpy references run
    _ext = None
if _ext is not None and getattr(_ext, 'ABI', None) != ABI:
    import warnings

    warnings.warn(f'wavy_triangulation.compiled.native was built from an older source (ABI '
                  f'{getattr(_ext, "ABI", None)}, expected {ABI}): the numpy references run; rebuild with '
                  'pip install -e .', RuntimeWarning, stacklevel=1)
    _ext = None

_ENABLED = _ext is not None and os.environ.get(ENV, '').strip().lower() != 'numpy'


def enabled() -> bool:
    """Whether the compiled kernels run (the extension is built and ``WAVY_TRIANGULATION_KERNELS`` is not
    ``numpy``)."""
    return _ENABLED


def extension() -> ModuleType:
    """The built extension (call only where :func:`enabled`)."""
    if _ext is None:
        raise RuntimeError('wavy_triangulation.compiled.native is not built (pip install -e . builds it)')
    return _ext
