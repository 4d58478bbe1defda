"""Input guards shared by the geometry modules, one clear line each.

An array of the wrong type or shape is a ValueError (our code passed it); a value a camera,
housing or interface cannot be built from (an index below 1, a zero normal, a thickness of
0 m, a matrix that is not a rotation) is a :class:`~wavy_triangulation.errors.GeometryError`."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields

import numpy as np

from ..errors import GeometryError


def finite_array(value: object, *, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """Return ``value`` as a float64 array, raising ``ValueError`` naming ``name``.

    ``shape`` entries of -1 match any length.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name} must be numeric, got {value!r}') from exc
    if shape is not None:
        ok = arr.ndim == len(shape) and all(s in (-1, a) for s, a in zip(shape, arr.shape))
        if not ok:
            raise ValueError(f'{name} must have shape {shape}, got {arr.shape}')
    if not np.all(np.isfinite(arr)):
        raise ValueError(f'{name} must be finite, got {arr.tolist()}')
    return arr


def unit_vector(value: object, *, name: str) -> np.ndarray:
    """Return the 3-vector ``value`` normalised to unit length; zero or NaN is an error."""
    vec = finite_array(value, name=name, shape=(3,))
    norm = float(np.linalg.norm(vec))
    if norm < 1e-12:
        raise GeometryError(f'{name} must be a non-zero 3-vector, got {vec.tolist()}')
    return vec / norm


def refractive_indices(values: Sequence[float], *, name: str) -> tuple[float, ...]:
    """Validate refractive indices: finite and >= 1."""
    arr = finite_array(values, name=name, shape=(-1,))
    if arr.size == 0 or np.any(arr < 1.0):
        raise GeometryError(f'{name} must all be >= 1 (refractive indices), got {arr.tolist()}')
    return tuple(float(v) for v in arr)


def positive_lengths(values: Sequence[float], *, name: str) -> tuple[float, ...]:
    """Validate distances/thicknesses: finite and > 0."""
    arr = finite_array(values, name=name, shape=(-1,))
    if np.any(arr <= 0):
        raise GeometryError(f'{name} must all be > 0 metres, got {arr.tolist()}')
    return tuple(float(v) for v in arr)


def rotation_matrix(value: object, *, name: str) -> np.ndarray:
    """Validate a 3x3 rotation matrix (orthonormal, det +1 within 1e-6)."""
    mat = finite_array(value, name=name, shape=(3, 3))
    if not np.allclose(mat @ mat.T, np.eye(3), atol=1e-6) or np.linalg.det(mat) < 0:
        raise GeometryError(f'{name} must be a proper rotation matrix, got {mat.tolist()}')
    return mat


class ValueEquality:
    """``==`` and ``hash`` by field values for frozen dataclasses that hold numpy arrays.

    Declare the dataclass with ``eq=False`` so these are not replaced.
    """

    def _value_key(self) -> tuple:
        def freeze(value: object) -> object:
            if isinstance(value, np.ndarray):
                return (value.shape, value.tobytes())
            return value
        return tuple(freeze(getattr(self, f.name)) for f in fields(self))  # type: ignore[arg-type]

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return self._value_key() == other._value_key()  # type: ignore[attr-defined]

    def __hash__(self) -> int:
        return hash(self._value_key())
