"""A table of named per-row arrays that are always kept in step (numpy only).

Per-track state is many arrays with one row per track: a track's pixels, its template
patches, its running sums, its point... They must be born, kept and forgotten together.
A :class:`ColumnTable` declares them once -- name, per-row shape, dtype, fill value
(:class:`Column`) -- and every operation acts on all of them at once:

* ``table.append(pixels=..., points=...)`` adds K rows; columns not given get their fill;
* ``table.keep(mask_or_index)`` keeps (and reorders) rows;
* ``table.grow(k)`` adds K rows of fill values; ``table.fill(rows)`` sets rows back to them;
* ``table.reset()`` drops every row; ``table.take(rows)`` is a new table of a copy of rows.

A column is read and written as an attribute: ``table.pixels`` is the stored array of shape
``(len(table),) + row shape`` (no copy; in-place writes such as ``table.sum += x`` or
``table.points[rows] = p`` are fine); assigning ``table.pixels = new`` replaces the column
and is checked. The invariant -- every column has exactly ``len(table)`` rows and its
declared row shape and dtype -- holds after every operation; anything that would break it
raises (a ``ValueError`` for a shape, a ``TypeError`` for a dtype: these are bugs, not bad input).

A row shape may name a size (``('views', 2)``) given when the table is made
(``sizes={'views': 2}``), so the declarations can sit at module level. Every operation is
vectorised over rows (one numpy call per column).
"""
from __future__ import annotations

import copy
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Column:
    """One declared column: ``name``, per-row ``shape`` (ints, or names of sizes the table is given),
    ``dtype`` and the ``fill`` value of rows that are grown, appended without it, or filled."""

    name: str
    shape: tuple[int | str, ...] = ()
    dtype: type | np.dtype = np.float64
    fill: object = 0

    def __post_init__(self) -> None:
        if not self.name.isidentifier() or self.name.startswith('_'):
            raise ValueError(f'a column name must be a public identifier, got {self.name!r}')
        if not isinstance(self.shape, tuple) or not all(
                isinstance(d, str) or (isinstance(d, (int, np.integer)) and d >= 0) for d in self.shape):
            raise ValueError(f'column {self.name}: shape must be a tuple of sizes >= 0 or size names, '
                             f'got {self.shape!r}')
        dtype = np.dtype(self.dtype)
        if dtype.kind not in 'biufc':
            raise ValueError(f'column {self.name}: dtype must be boolean or numeric, got {dtype}')
        with warnings.catch_warnings():
            warnings.simplefilter('ignore')  # a fill that does not fit is refused below, not warned about
            fill = np.asarray(self.fill)
            cast = fill.astype(dtype) if fill.dtype.kind in 'biufc' else None
        both_nan = cast is not None and dtype.kind in 'fc' and bool(np.isnan(fill)) and bool(np.isnan(cast))
        if fill.ndim != 0 or cast is None or not (both_nan or bool(cast == fill)):
            raise ValueError(f'column {self.name}: fill {self.fill!r} is not a {dtype} scalar')


class ColumnTable:
    """Rows of the declared ``columns``, kept in step (module docstring).

    ``sizes`` resolves the size names in the columns' shapes; the table starts with ``rows``
    rows of fill values, or with non-empty ``values`` (column name -> array with one row per row;
    columns not given are filled), which must all have the same number of rows."""

    def __init__(self, columns: Sequence[Column], *, sizes: Mapping[str, int] | None = None, rows: int = 0,
                 values: Mapping[str, object] | None = None) -> None:
        sizes = dict(sizes or {})
        names = [c.name for c in columns]
        if len(set(names)) != len(names):
            raise ValueError(f'column names must be unique, got {names}')
        clash = [n for n in names if hasattr(type(self), n)]
        if clash:
            raise ValueError(f'column names {clash} are taken by {type(self).__name__} attributes')
        shapes = {}
        for c in columns:
            unknown = [d for d in c.shape if isinstance(d, str) and d not in sizes]
            if unknown:
                raise ValueError(f'column {c.name}: no size given for {", ".join(unknown)}')
            shapes[c.name] = tuple(int(sizes[d]) if isinstance(d, str) else int(d) for d in c.shape)
        object.__setattr__(self, '_columns', {c.name: c for c in columns})
        object.__setattr__(self, '_shapes', shapes)
        object.__setattr__(self, '_n', 0)
        if not values:
            for c in columns:
                object.__setattr__(self, c.name, self._filled(c, int(rows)))
            object.__setattr__(self, '_n', int(rows))
        else:
            for c in columns:
                object.__setattr__(self, c.name, self._filled(c, 0))
            self.append(**values)

    # ------------------------------------------------------------ columns
    @property
    def columns(self) -> tuple[Column, ...]:
        """The declared columns, in declaration order."""
        return tuple(self._columns.values())

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._columns)

    def row_shape(self, name: str) -> tuple[int, ...]:
        """The resolved per-row shape of column ``name``."""
        return self._shapes[self._column(name).name]

    def __len__(self) -> int:
        return self._n

    def __getattr__(self, name: str) -> np.ndarray:
        # only reached for a name that is not stored: a column is an instance attribute
        if name.startswith('_'):
            raise AttributeError(name)
        raise AttributeError(f'{type(self).__name__} has no column {name!r} (columns: {", ".join(self._columns)})')

    def __setattr__(self, name: str, value: object) -> None:
        """Replace a whole column, checked against its declared shape, dtype and the row count."""
        col = self._column(name)
        object.__setattr__(self, name, self._checked(col, value, self._n))

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f'columns of a {type(self).__name__} cannot be deleted')

    def __repr__(self) -> str:
        cols = ', '.join(f'{n}{self._shapes[n]}' for n in self._columns)
        return f'{type(self).__name__}({self._n} rows: {cols})'

    def _column(self, name: str) -> Column:
        try:
            return self._columns[name]
        except KeyError:
            raise AttributeError(f'{type(self).__name__} has no column {name!r} '
                                 f'(columns: {", ".join(self._columns)})') from None

    def _filled(self, col: Column, k: int) -> np.ndarray:
        return np.full((k,) + self._shapes[col.name], col.fill, dtype=col.dtype)

    def _checked(self, col: Column, value: object, rows: int) -> np.ndarray:
        """``value`` as column ``col`` with ``rows`` rows (no copy when it already is one)."""
        arr = np.asarray(value)
        dtype = np.dtype(col.dtype)
        if arr.dtype != dtype:
            if arr.size and not np.can_cast(arr.dtype, dtype, casting='same_kind'):
                raise TypeError(f'column {col.name} holds {dtype}, got {arr.dtype}')
            arr = arr.astype(dtype)
        want = (rows,) + self._shapes[col.name]
        if arr.shape != want:
            raise ValueError(f'column {col.name} must have shape {want} ({rows} rows), got {arr.shape}')
        return arr

    # ------------------------------------------------------------ rows
    def append(self, **values: object) -> np.ndarray:
        """Add rows: ``values`` maps column names to arrays of K rows each (the others get their fill);
        returns the new rows' indices (K,)."""
        for name in values:
            self._column(name)
        counts = {len(np.asarray(v)) if np.ndim(v) else -1 for v in values.values()}
        if len(counts) != 1 or -1 in counts:
            lengths = {n: (np.shape(v)[:1] or ('scalar',))[0] for n, v in values.items()}
            raise ValueError(f'append needs at least one column and the same number of rows in each, got {lengths}')
        k = counts.pop()
        new = {}
        for col in self._columns.values():
            add = self._checked(col, values[col.name], k) if col.name in values else self._filled(col, k)
            new[col.name] = np.concatenate([self.__dict__[col.name], add])
        return self._replace_rows(new, self._n + k, np.arange(self._n, self._n + k))

    def grow(self, k: int) -> np.ndarray:
        """Add ``k`` rows of fill values; returns their indices (k,)."""
        if int(k) < 0:
            raise ValueError(f'cannot grow a table by {k} rows')
        new = {c.name: np.concatenate([self.__dict__[c.name], self._filled(c, int(k))]) for c in self.columns}
        return self._replace_rows(new, self._n + int(k), np.arange(self._n, self._n + int(k)))

    def keep(self, rows: np.ndarray | Sequence[int] | Sequence[bool]) -> None:
        """Keep only ``rows``: a boolean mask (len(self),) or row indices (in their order)."""
        index = self._index(rows)
        self._replace_rows({n: self.__dict__[n][index] for n in self._columns}, len(index), index)

    def take(self, rows: np.ndarray | Sequence[int] | Sequence[bool]) -> 'ColumnTable':
        """A new table of the same kind with a copy of ``rows`` (a mask or indices); this one is unchanged."""
        index = self._index(rows)
        out = copy.copy(self)
        for n in self._columns:
            object.__setattr__(out, n, self.__dict__[n][index])
        object.__setattr__(out, '_n', len(index))
        return out

    def fill(self, rows: np.ndarray | Sequence[int] | Sequence[bool]) -> None:
        """Set ``rows`` (a mask or indices) of every column back to its fill value."""
        index = self._index(rows)
        for c in self.columns:
            self.__dict__[c.name][index] = c.fill

    def reset(self) -> None:
        """Drop every row."""
        self._replace_rows({c.name: self._filled(c, 0) for c in self.columns}, 0, np.zeros(0, np.int64))

    def _index(self, rows: np.ndarray | Sequence[int] | Sequence[bool]) -> np.ndarray:
        sel = np.asarray(rows)
        if sel.dtype == bool:
            if sel.shape != (self._n,):
                raise ValueError(f'a row mask must have shape ({self._n},), got {sel.shape}')
            return np.flatnonzero(sel)
        if sel.size == 0:
            return np.zeros(0, np.int64)
        if sel.ndim != 1 or sel.dtype.kind not in 'iu':
            raise ValueError(f'rows must be a boolean mask or 1-d integer indices, got {sel.dtype} {sel.shape}')
        if sel.min() < -self._n or sel.max() >= self._n:
            raise IndexError(f'row index out of range for a table of {self._n} rows')
        return sel

    def _replace_rows(self, arrays: Mapping[str, np.ndarray], n: int, rows: np.ndarray) -> np.ndarray:
        for name, arr in arrays.items():
            if len(arr) != n:  # the invariant; every path above keeps it, this is the guard
                raise AssertionError(f'column {name} would have {len(arr)} rows, the table {n}')
            object.__setattr__(self, name, arr)
        object.__setattr__(self, '_n', n)
        return rows

