"""What every estimator returns for one track: the ML point, its box, status."""
from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import TypeVar

import numpy as np


class EstimateStatus(enum.IntFlag):
    """Why an estimate is (not) usable; ``OK`` alone means it is."""

    OK = 0
    TOO_FEW_VIEWS = 1        # fewer than two views with a finite pixel
    NO_FRAMES = 2            # nothing accumulated yet
    NAN_INPUT = 4            # some pixels were NaN/inf and were ignored
    BELOW_SURFACE = 8        # the optimum is not above the water surface
    NOT_VISIBLE = 16         # a view cannot see the optimum (behind it / outside Snell's window)
    NOT_CONVERGED = 32       # the optimiser stopped before its tolerance
    LOST = 64                # the tracker reported the track lost: no further updates
    OUTSIDE_GRID = 128       # (grid estimators) the optimum is on the edge of the voxel volume

    @property
    def usable(self) -> bool:
        """True when the point and box can be published (:func:`usable`)."""
        return bool(usable(int(self)))


# the flags an estimate can carry and still be usable: non-finite pixels that were skipped, and a
# loss reported by the tracker (updates stopped; what was estimated before the loss is kept)
_BENIGN = int(EstimateStatus.NAN_INPUT | EstimateStatus.LOST)
_Status = TypeVar('_Status', int, np.ndarray)


def usable(status: _Status) -> _Status:
    """The one rule for a usable estimate: its point and box mean what they say, i.e. ``status`` carries no
    flag but ``NAN_INPUT`` and ``LOST``. ``status``: an :class:`EstimateStatus` or int (-> bool), or an
    int array of any shape (-> bool array of that shape)."""
    return (status & ~_BENIGN) == 0


@dataclass(frozen=True)
class TrackEstimate:
    """ML estimate of one airborne point (rig frame, metres).

    Attributes:
        point: (3,) ML estimate ``A_hat``; NaN when no estimate could be made
            (NO_FRAMES, TOO_FEW_VIEWS), otherwise kept even when flagged (e.g.
            OUTSIDE_GRID, so a caller can re-centre a grid): check ``usable``
            before publishing.
        box_min, box_max: (3,) axis-aligned box of the uncertainty set
            ``Psi = {X : S(X) - S(A_hat) < 2 log(1/tau)}`` (Alterman eq. 24 / 33).
        covariance: (3, 3) covariance of ``A_hat`` (inverse Fisher information,
            widened for correlated distortion when that correction is on).
        n_frames: frames accumulated.
        status: :class:`EstimateStatus` flags.
        cost: ``S(A_hat)`` (or the mixture's negative log-likelihood), for diagnostics.
    """

    point: np.ndarray
    box_min: np.ndarray
    box_max: np.ndarray
    covariance: np.ndarray
    n_frames: int
    status: EstimateStatus
    cost: float = float('nan')

    @property
    def usable(self) -> bool:
        return self.status.usable

    def box_contains(self, x: np.ndarray) -> bool:
        """Whether ``x`` (3,) lies inside the uncertainty box."""
        x = np.asarray(x, dtype=np.float64)
        return bool(np.all(x >= self.box_min) and np.all(x <= self.box_max))

    @classmethod
    def failed(cls, status: EstimateStatus, n_frames: int = 0) -> 'TrackEstimate':
        nan3 = np.full(3, np.nan)
        return cls(nan3, nan3.copy(), nan3.copy(), np.full((3, 3), np.nan), n_frames, status)
