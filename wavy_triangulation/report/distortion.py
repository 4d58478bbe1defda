"""The online distortion statistics of an output bag over time, from its ``/diagnostics`` statuses.

A replay (and the node) logs, per frame, a DiagnosticArray whose one status is named
``outputs.encoders.DISTORTION_STATUS``: per camera ``<camera>.sigma_x_px``, ``.sigma_y_px``,
``.xy_correlation``, ``.lag1`` and ``.residuals`` as text (4 significant digits), level WARN while
a sudden change of the distortion (a boat wake) is being followed -- its message then names the
cameras -- else OK. :func:`distortion_status` picks that status out of a decoded message (the
output bag's reader, ``output_bag.read_output_bag``, hands it every ``/diagnostics`` message),
:func:`distortion_series` makes the series of arrays, :func:`warn_intervals` the WARN stretches
and :func:`true_sigma` the ground truth's per-frame sigma, where the sidecar has it, to compare.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError
from ..outputs.encoders import DISTORTION_STATUS, DiagnosticLevel

if TYPE_CHECKING:  # only a type here: the output bag's reader needs no sidecar machinery
    from .truth_file import GroundTruth

FIELDS = ('sigma_x_px', 'sigma_y_px', 'xy_correlation', 'lag1', 'residuals')
"""The values of each camera in a distortion status (``<camera>.<field>``), in this order."""
SUDDEN_PREFIX = 'sudden change of the distortion in '  # a WARN message: this, the cameras, ': following it'


@dataclass(frozen=True)
class DistortionStatus:
    """One distortion status as logged: the frame's ``stamp_ns`` (the message's header), its ``level``,
    ``message`` and key/``values`` (the values as text)."""

    stamp_ns: int
    level: int
    message: str
    values: dict[str, str]


@dataclass(frozen=True)
class CameraDistortion:
    """One camera's statistics per frame (F frames): ``sigma_px`` (F, 2) along image x and y, ``xy_correlation``
    (F,), ``lag1`` (F,) the lag-1 temporal correlation, ``residuals`` (F,) the residuals the estimate rests on,
    ``sudden`` (F,) a WARN status naming this camera (one naming none counts for every camera)."""

    name: str
    sigma_px: np.ndarray
    xy_correlation: np.ndarray
    lag1: np.ndarray
    residuals: np.ndarray
    sudden: np.ndarray


@dataclass(frozen=True)
class DistortionSeries:
    """The distortion statuses of an output bag in stamp order: ``stamps_ns`` (F,), one :class:`CameraDistortion`
    per camera (view order) and ``warn`` (F,): the status was WARN (a sudden change being followed)."""

    stamps_ns: np.ndarray
    cameras: tuple[CameraDistortion, ...]
    warn: np.ndarray

    def __len__(self) -> int:
        return len(self.stamps_ns)

    @property
    def names(self) -> tuple[str, ...]:
        """The cameras' names, in view order."""
        return tuple(c.name for c in self.cameras)

    @property
    def seconds(self) -> np.ndarray:
        """(F,) time of each status since the first (s)."""
        return (self.stamps_ns - self.stamps_ns[0]) / 1e9


@dataclass(frozen=True)
class TrueSigma:
    """The ground truth's sigma per simulated frame: ``seconds`` (K,) since the series' first status and
    ``sigma_px`` (K, C, 2) for the series' C cameras (NaN where unknown)."""

    seconds: np.ndarray
    sigma_px: np.ndarray


def _stamp_ns(msg: object) -> int:
    st = msg.header.stamp  # type: ignore[attr-defined]
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def distortion_status(msg: object) -> DistortionStatus | None:
    """The distortion status of a decoded ``diagnostic_msgs/DiagnosticArray`` (None: it has none)."""
    for status in getattr(msg, 'status', ()):
        if status.name == DISTORTION_STATUS:
            return DistortionStatus(_stamp_ns(msg), int(status.level), str(status.message),
                                    {str(kv.key): str(kv.value) for kv in status.values})
    return None


def camera_names(status: DistortionStatus) -> tuple[str, ...]:
    """The cameras a status has values of (those with ``<camera>.sigma_x_px``), in the order logged."""
    return tuple(key.partition('.')[0] for key in status.values if key.partition('.')[2] == FIELDS[0])


def _texts(statuses: Sequence[DistortionStatus], cameras: tuple[str, ...]) -> np.ndarray:
    """The values' text (F, C, len(FIELDS)); InputError naming the first status that lacks one."""
    try:
        return np.array([[[s.values[f'{c}.{f}'] for f in FIELDS] for c in cameras] for s in statuses], dtype=str)
    except KeyError as exc:
        bad = next(s for s in statuses if exc.args[0] not in s.values)
        raise InputError(f'the distortion status at stamp {bad.stamp_ns} ns lacks the value {exc.args[0]!r} '
                         f'(the first one has cameras {", ".join(cameras)})') from None


def _numbers(texts: np.ndarray, statuses: Sequence[DistortionStatus], cameras: tuple[str, ...]) -> np.ndarray:
    """``texts`` as float64; InputError naming the first value that is not a number."""
    try:
        return texts.astype(np.float64)
    except ValueError:
        pass
    out = np.empty(texts.shape)
    for (f, c, k), text in np.ndenumerate(texts):  # only for the error: which value it is
        try:
            out[f, c, k] = float(text)
        except ValueError:
            raise InputError(f'the distortion status at stamp {statuses[f].stamp_ns} ns has '
                             f'{cameras[c]}.{FIELDS[k]} = {str(text)!r}, not a number') from None
    return out


def sudden_cameras(status: DistortionStatus, cameras: tuple[str, ...]) -> np.ndarray:
    """(C,) the cameras a status says a sudden change is followed in: none if it is not WARN; those its
    message names (:data:`SUDDEN_PREFIX`), every camera if it names none of them."""
    if status.level != DiagnosticLevel.WARN:
        return np.zeros(len(cameras), bool)
    named = status.message.removeprefix(SUDDEN_PREFIX).rsplit(': ', 1)[0].split(', ') \
        if status.message.startswith(SUDDEN_PREFIX) else []
    flags = np.isin(np.array(cameras, dtype=object), np.array(named, dtype=object))
    return flags if flags.any() else np.ones(len(cameras), bool)


def distortion_series(statuses: Sequence[DistortionStatus]) -> DistortionSeries | None:
    """The series of ``statuses`` (any order; sorted by stamp), with the cameras of the first one (None: there
    are no statuses); InputError (one line) if one lacks a value of those cameras or a value is not a number."""
    if not statuses:
        return None
    statuses = sorted(statuses, key=lambda s: s.stamp_ns)
    cameras = camera_names(statuses[0])
    if not cameras:
        raise InputError(f'the distortion status at stamp {statuses[0].stamp_ns} ns has no '
                         f"'<camera>.{FIELDS[0]}' value")
    values = _numbers(_texts(statuses, cameras), statuses, cameras)  # (F, C, 5)
    sudden = np.array([sudden_cameras(s, cameras) for s in statuses], dtype=bool).reshape(len(statuses), -1)
    per_camera = tuple(CameraDistortion(name, values[:, c, :2], values[:, c, 2], values[:, c, 3], values[:, c, 4],
                                        sudden[:, c]) for c, name in enumerate(cameras))
    return DistortionSeries(np.array([s.stamp_ns for s in statuses], dtype=np.int64), per_camera,
                            np.array([s.level == DiagnosticLevel.WARN for s in statuses], dtype=bool))


def runs(flags: np.ndarray) -> np.ndarray:
    """(S, 2) first and last index of each run of consecutive True in ``flags`` (F,)."""
    edges = np.diff(np.concatenate([[0], np.asarray(flags, dtype=np.int8), [0]]))
    return np.stack([np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1], axis=1)


def warn_intervals(series: DistortionSeries) -> np.ndarray:
    """(S, 2) start and end (s since the first status) of each WARN stretch, widened by half the median
    frame interval on either side (a single WARN frame is a stretch one interval wide)."""
    t = series.seconds
    half = float(np.median(np.diff(t))) / 2 if len(t) > 1 else 0.0
    idx = runs(series.warn)
    return np.stack([t[idx[:, 0]] - half, t[idx[:, 1]] + half], axis=1) if len(idx) else np.zeros((0, 2))


def _view_index(truth: GroundTruth, names: tuple[str, ...]) -> np.ndarray | None:
    """For each camera, its view in the truth: by name if the truth names them all, else by position when
    the counts agree (the views are in view order in both); None if neither."""
    views = list(truth.views)
    if all(n in views for n in names):
        return np.array([views.index(n) for n in names])
    return np.arange(len(names)) if len(names) == len(views) else None


def true_sigma(truth: GroundTruth | None, series: DistortionSeries) -> TrueSigma | None:
    """The truth's ``distortion_sigma_px`` (frames x views x 2, optional in a sidecar) for the series'
    cameras, on the series' time axis; None without a truth, without it, or if it does not fit the views."""
    raw = getattr(truth, 'distortion_sigma_px', None)
    if truth is None or raw is None:
        return None
    try:
        sigma = np.asarray(raw, dtype=np.float64)  # JSON null: NaN
    except (TypeError, ValueError):  # ragged or not numbers: the sidecar's reader owns its checks
        return None
    index = _view_index(truth, series.names)
    if sigma.ndim != 3 or sigma.shape[1:] != (len(truth.views), 2) or not len(sigma) or index is None:
        return None
    stamps = truth.frame_stamp_ns(np.arange(len(sigma)))
    return TrueSigma((stamps - series.stamps_ns[0]) / 1e9, sigma[:, index, :])
