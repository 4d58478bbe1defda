"""The one rule for a usable estimate, for a single status and for arrays of them."""
from __future__ import annotations

import numpy as np

from wavy_triangulation.estimation.track_estimate import EstimateStatus, TrackEstimate, usable


def test_only_skipped_pixels_and_a_reported_loss_leave_an_estimate_usable() -> None:
    benign = {EstimateStatus.OK, EstimateStatus.NAN_INPUT, EstimateStatus.LOST,
              EstimateStatus.NAN_INPUT | EstimateStatus.LOST}
    flags = list(EstimateStatus)
    for value in range(256):
        s = EstimateStatus(value)
        want = all(f in (EstimateStatus.NAN_INPUT, EstimateStatus.LOST) for f in flags if f and f & s)
        assert s.usable is want and (s in benign) is want, s
        assert usable(value) == want and TrackEstimate.failed(s).usable is want
    statuses = np.arange(256, dtype=np.int64).reshape(16, 16)
    assert np.array_equal(usable(statuses), [[EstimateStatus(int(v)).usable for v in row] for row in statuses])
