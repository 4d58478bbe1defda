"""The cloud layouts: packed bytes read back, a cloud of another layout refused in one line."""
from __future__ import annotations

import numpy as np
import pytest

from output_estimates import sample_estimates
from wavy_triangulation.errors import InputError
from wavy_triangulation.outputs.layout import CLOUD_DTYPE, TRACK_DTYPE, cloud_array, decode_cloud, track_array
from wavy_triangulation.pipeline import FrameEstimates


def test_clouds_read_back_from_their_bytes() -> None:
    est = sample_estimates(7, n_tracks=4)
    cloud = decode_cloud(cloud_array(est).tobytes(), 44, 7)
    np.testing.assert_array_equal(cloud['x'], est.points[:, 0].astype(np.float32))
    np.testing.assert_array_equal(cloud['z_max'], est.box_max[:, 2].astype(np.float32))
    np.testing.assert_array_equal(cloud['id'], est.ids)
    tracks = decode_cloud(track_array(est).tobytes(), 20, 4, TRACK_DTYPE)
    np.testing.assert_array_equal(tracks['v1'], est.track_pixels[:, 1, 1].astype(np.float32))
    assert CLOUD_DTYPE.itemsize == 44 and TRACK_DTYPE.itemsize == 20


def test_ids_beyond_uint32_wrap_instead_of_failing() -> None:
    z = np.zeros((2, 3))
    est = FrameEstimates.from_arrays(1, np.array([2**32 + 5, 7]), z, z, z + 1, np.zeros((2, 3, 3)), np.ones(2, int))
    assert cloud_array(est)['id'].tolist() == [5, 7]


def test_a_column_cannot_be_assigned_past_its_batch() -> None:
    """Assigning ``est.ids`` would shadow the batch's column: the cloud would mix the two."""
    est = sample_estimates(3)
    with pytest.raises(AttributeError, match='column of its batch'):
        est.ids = np.array([7])
    with pytest.raises(AttributeError, match='set once'):
        est.published = np.ones(3, bool)
    est.tracks_alive = 9  # the frame's own fields are its to set
    assert len(cloud_array(est)) == 3 and est.tracks_alive == 9


def test_another_layout_or_short_data_is_refused() -> None:
    with pytest.raises(InputError, match='point_step 16 is not 44'):
        decode_cloud(bytes(160), 16, 10)
    with pytest.raises(InputError, match='shorter than 3 points'):
        decode_cloud(bytes(100), 44, 3)
