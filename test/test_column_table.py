"""ColumnTable: declared columns stay in step through append / keep / grow / fill / reset / take."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.column_table import Column, ColumnTable

COLUMNS = (
    Column('ids', (), np.int64, -1),
    Column('pixels', ('views', 2), np.float64, np.nan),
    Column('patch', ('views', 'side', 'side'), np.float32, 0.0),
    Column('count', (), np.int64, 1),
    Column('seen', ('views',), bool, False),
)
SIZES = {'views': 3, 'side': 4}


def _rows_for(ids: np.ndarray) -> dict[str, np.ndarray]:
    """Row values that are a known function of the id, so any row can be checked against its id."""
    ids = np.asarray(ids, np.int64)
    k = len(ids)
    pixels = ids[:, None, None] * 10.0 + np.arange(3)[None, :, None] + np.array([0.25, 0.5])[None, None]
    patch = np.broadcast_to((ids % 97).astype(np.float32)[:, None, None, None], (k, 3, 4, 4)).copy()
    seen = (ids[:, None] + np.arange(3)[None]) % 2 == 0
    return {'ids': ids, 'pixels': pixels, 'patch': patch, 'seen': seen}


def _assert_rows_match_their_ids(t: ColumnTable) -> None:
    expected = _rows_for(t.ids)
    for name, want in expected.items():
        assert np.array_equal(getattr(t, name), want), name
    for c in t.columns:
        assert getattr(t, c.name).shape == (len(t),) + t.row_shape(c.name)
        assert getattr(t, c.name).dtype == np.dtype(c.dtype)


def test_sizes_by_name_give_the_row_shapes_and_a_new_table_is_empty() -> None:
    t = ColumnTable(COLUMNS, sizes=SIZES)
    assert len(t) == 0 and t.names == ('ids', 'pixels', 'patch', 'count', 'seen')
    assert t.row_shape('pixels') == (3, 2) and t.row_shape('patch') == (3, 4, 4)
    assert t.pixels.shape == (0, 3, 2) and t.patch.dtype == np.float32 and t.seen.dtype == bool


def test_append_keep_and_reorder_keep_every_column_in_step() -> None:
    rng = np.random.default_rng(3)
    t = ColumnTable(COLUMNS, sizes=SIZES)
    next_id = 0
    for step in range(30):
        k = int(rng.integers(0, 7))
        new = t.append(**_rows_for(np.arange(next_id, next_id + k)))
        assert np.array_equal(new, np.arange(len(t) - k, len(t)))
        next_id += k
        if step % 3 == 0 and len(t):
            t.keep(rng.random(len(t)) < 0.7)          # a mask
        elif step % 3 == 1 and len(t):
            t.keep(rng.permutation(len(t))[:len(t) - 1])  # indices, in their (shuffled) order
        _assert_rows_match_their_ids(t)
        assert (t.count == 1).all()  # never given: the fill, carried along by keep
    assert len(t) > 0


def test_in_place_writes_change_the_stored_column() -> None:
    t = ColumnTable(COLUMNS, sizes=SIZES, values=_rows_for(np.arange(4)))
    t.count += 2
    t.pixels[1, 0] = -1.0
    assert np.array_equal(t.count, [3, 3, 3, 3]) and np.array_equal(t.pixels[1, 0], [-1.0, -1.0])


def test_omitted_columns_grow_and_fill_get_the_declared_fill_values() -> None:
    t = ColumnTable(COLUMNS, sizes=SIZES)
    t.append(ids=np.array([7, 8]))
    assert np.isnan(t.pixels).all() and (t.patch == 0).all() and (t.count == 1).all() and not t.seen.any()
    t.pixels[:] = 5.0
    t.count[:] = 9
    rows = t.grow(3)
    assert np.array_equal(rows, [2, 3, 4]) and len(t) == 5
    assert np.array_equal(t.ids, [7, 8, -1, -1, -1]) and (t.pixels[:2] == 5.0).all() and np.isnan(t.pixels[2:]).all()
    t.fill(np.array([0]))
    assert t.ids[0] == -1 and np.isnan(t.pixels[0]).all() and t.count[0] == 1
    assert t.ids[1] == 8 and (t.pixels[1] == 5.0).all() and t.count[1] == 9  # other rows untouched
    t.fill(np.array([False, True, False, False, False]))
    assert (t.ids == -1).all()
    assert np.array_equal(ColumnTable(COLUMNS, sizes=SIZES, rows=2).count, [1, 1])


def test_reset_drops_every_row_of_every_column() -> None:
    t = ColumnTable(COLUMNS, sizes=SIZES, values=_rows_for(np.arange(5)))
    t.reset()
    assert len(t) == 0 and all(len(getattr(t, n)) == 0 for n in t.names)
    assert t.patch.shape == (0, 3, 4, 4)
    t.append(**_rows_for(np.array([11])))
    _assert_rows_match_their_ids(t)


def test_take_copies_rows_into_a_table_of_the_same_kind_and_leaves_the_original() -> None:
    class Tracks(ColumnTable):
        def __init__(self, **values: object) -> None:
            super().__init__(COLUMNS, sizes=SIZES, values=values)

    t = Tracks(**_rows_for(np.arange(6)))
    sub = t.take(np.array([4, 1]))
    assert type(sub) is Tracks and len(sub) == 2 and len(t) == 6
    assert np.array_equal(sub.ids, [4, 1])
    _assert_rows_match_their_ids(sub)
    sub.pixels[:] = 0.0
    _assert_rows_match_their_ids(t)  # a copy
    assert len(t.take(np.zeros(6, bool))) == 0


def test_assigning_a_column_checks_its_rows_shape_and_dtype() -> None:
    t = ColumnTable(COLUMNS, sizes=SIZES, values=_rows_for(np.arange(4)))
    with pytest.raises(ValueError, match='ids.*shape'):
        t.ids = np.arange(3)  # one row short: the columns would fall out of step
    with pytest.raises(ValueError, match='pixels.*shape'):
        t.pixels = np.zeros((4, 2, 2))  # wrong row shape
    with pytest.raises(TypeError, match='ids'):
        t.ids = np.zeros(4)  # float into an integer column
    with pytest.raises(TypeError, match='seen'):
        t.seen = np.zeros((4, 3), np.int64)
    with pytest.raises(AttributeError, match="no column 'nope'"):
        t.nope = np.zeros(4)
    with pytest.raises(AttributeError, match="no column 'nope'"):
        _ = t.nope
    t.patch = np.ones((4, 3, 4, 4))  # float64 into float32: same kind, stored as declared
    assert t.patch.dtype == np.float32
    assert len(t) == 4 and all(len(getattr(t, n)) == 4 for n in t.names)


def test_append_refuses_rows_that_would_not_line_up() -> None:
    t = ColumnTable(COLUMNS, sizes=SIZES)
    with pytest.raises(ValueError, match='same number of rows'):
        t.append(ids=np.arange(3), pixels=np.zeros((2, 3, 2)))
    with pytest.raises(ValueError, match='pixels.*shape'):
        t.append(ids=np.arange(2), pixels=np.zeros((2, 2, 2)))
    with pytest.raises(ValueError, match='at least one column'):
        t.append()
    with pytest.raises(AttributeError, match='no column'):
        t.append(idz=np.arange(2))
    assert len(t) == 0 and all(len(getattr(t, n)) == 0 for n in t.names)  # nothing half-appended


def test_selections_are_checked() -> None:
    t = ColumnTable(COLUMNS, sizes=SIZES, values=_rows_for(np.arange(4)))
    with pytest.raises(ValueError, match='mask'):
        t.keep(np.ones(3, bool))
    with pytest.raises(IndexError):
        t.keep(np.array([0, 4]))
    with pytest.raises(ValueError, match='rows must be'):
        t.keep(np.array([0.0, 1.0]))
    with pytest.raises(ValueError, match='grow'):
        t.grow(-1)
    assert len(t) == 4


@pytest.mark.parametrize('column', [
    lambda: Column('n', (), np.int64, np.nan),     # NaN is no integer
    lambda: Column('n', (), np.uint8, -1),         # out of range
    lambda: Column('n', (), np.int64, 0.5),
    lambda: Column('b', (), bool, 2),
    lambda: Column('x', (), np.float64, (0.0, 1.0)),  # not a scalar
    lambda: Column('x', (-1,), np.float64, 0.0),
    lambda: Column('_x', (), np.float64, 0.0),
    lambda: Column('s', (), np.str_, ''),
])
def test_bad_declarations_are_refused(column) -> None:
    with pytest.raises(ValueError):
        column()


def test_bad_tables_are_refused() -> None:
    with pytest.raises(ValueError, match='no size given for views'):
        ColumnTable(COLUMNS, sizes={'side': 4})
    with pytest.raises(ValueError, match='unique'):
        ColumnTable([Column('a'), Column('a')])
    with pytest.raises(ValueError, match='taken'):
        ColumnTable([Column('keep')])  # would hide the method
