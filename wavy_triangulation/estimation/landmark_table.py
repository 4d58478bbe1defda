"""Landmarks: one per static airborne point, with one id for the whole bag (no ROS, no images).

A landmark owns the likelihood of its point: its row of the track accumulator is keyed by the
landmark's id, so its sufficient statistics keep accumulating (Alterman et al. 2017 eq. 31: S(X)
sums over every frame the point was measured in) across as many 2D tracks as feed it. A front-end
track feeds one landmark; when the track is lost the landmark stays, and goes through, by the
time since its last measurement ``age``:

* ``live``     a track feeds it;
* ``stale``    its track was lost and ``age <= publish_lost_s``: still published, point and box as they
  were (nothing new was measured, so nothing changes);
* ``dormant``  ``publish_lost_s < age <= retain_s``: not published; a new track consistent with it
  continues it (``reassociation``);
* evicted      older than ``retain_s``, or the oldest non-live ones beyond ``max_landmarks``: forgotten
  (memory is bounded).

A landmark on probation -- fewer than ``min_frames`` frames, never published -- whose track the
front end aborts for stereo inconsistency is evicted at once: a birth that fails the refractive
stereo check over its first frames is never published and never continued.

Appearance: besides the birth template of its track, a landmark keeps up to ``looks - 1`` later looks
per view (its patch at the tracked pixel every ``looks_every`` measured frames, the oldest replaced
first). Refraction shears a patch differently every frame, so one template misses the point under
another distortion more often than a few do: re-finding feature points of the rough scene (sigma ~14
px) in a +-38 px window, the best NCC peak is the point for 64 % of tries with the birth template
alone, 77 % with the best of three looks, 83 % with six (``appearance`` returns them all, birth first).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..column_table import Column, ColumnTable
from ..settings.table import default

LANDMARK_COLUMNS = (
    Column('ids', (), np.int64, -1),
    Column('track', (), np.int64, -1),               # the front-end track feeding it (-1: none)
    Column('first_ns', (), np.int64, 0),             # stamp of its first measurement
    Column('last_ns', (), np.int64, 0),              # stamp of its last measurement
    Column('frames', (), np.int64, 0),               # frames measured
    Column('published', (), bool, False),            # published at least once
    Column('templates', ('views', 'patch', 'patch'), np.float32, 0.0),  # appearance when last tracked
    # the views the templates were taken in (vision.template_map.template_view; NaN: not known, a static rig)
    Column('template_view', ('views', 3, 3), np.float64, np.nan),
    Column('looks', ('views', 'looks', 'patch', 'patch'), np.float32, 0.0),  # later looks (module docstring)
    Column('looks_n', (), np.int64, 0),              # later looks taken so far
)


@dataclass(frozen=True)
class LandmarkParams:
    """Landmark lifecycle (module docstring; validated on construction)."""

    publish_lost_s: float = default('landmarks.publish_lost')
    retain_s: float = default('landmarks.retain')
    max_landmarks: int = default('landmarks.max_landmarks')
    # births continue a landmark they match (estimation.reassociation); off: only re-detections do, which
    # are unambiguous by construction (a unique peak of the landmark's own template in its window) and
    # run before the births, so a found landmark's cell gets no birth (measured on a sigma ~8 px scene:
    # 0.3 % wrong with re-detections alone, 1-2 % with births too, see bench/long_horizon.py)
    reassociate: bool = False
    mass_loss_fraction: float = 0.3   # more of the live tracks than this lost in one frame: a WARN
    looks: int = 3                    # templates per view kept for re-finding it: the birth one and later ones
    looks_every: int = 5              # measured frames between two later looks

    def __post_init__(self) -> None:
        for name in ('publish_lost_s', 'retain_s'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v >= 0):
                raise ValueError(f'LandmarkParams.{name} must be >= 0 s, got {v!r}')
        if self.retain_s < self.publish_lost_s:
            raise ValueError(f'LandmarkParams.retain_s ({self.retain_s}) must be >= publish_lost_s '
                             f'({self.publish_lost_s})')
        if not isinstance(self.max_landmarks, (int, np.integer)) or self.max_landmarks < 1:
            raise ValueError(f'LandmarkParams.max_landmarks must be an integer >= 1, got {self.max_landmarks!r}')
        for name in ('looks', 'looks_every'):
            if not isinstance(getattr(self, name), (int, np.integer)) or getattr(self, name) < 1:
                raise ValueError(f'LandmarkParams.{name} must be an integer >= 1, got {getattr(self, name)!r}')
        if not 0.0 < self.mass_loss_fraction <= 1.0:
            raise ValueError(f'LandmarkParams.mass_loss_fraction must be in (0, 1], got {self.mass_loss_fraction!r}')


@dataclass
class LandmarkCounts:
    """One frame's landmark bookkeeping: ``live`` (fed by a track), ``stale`` (lost, still published),
    ``dormant`` (kept for re-association), ``born`` (new landmarks), ``reassociated`` (born tracks that
    continued a landmark), ``redetected`` (lost landmarks found again at their prediction), ``withdrawn`` (births where a lost
    landmark must be: not started), ``evicted``, ``rejected`` (births aborted on probation), ``lost`` (tracks lost,
    by reason name), ``rescued`` (tracks LK lost that the front end's template search found in the same
    frame), ``median_age_s`` of the published landmarks (since their first measurement),
    ``mass_loss`` (more than ``mass_loss_fraction`` of the live tracks lost in this frame)."""

    live: int = 0
    stale: int = 0
    dormant: int = 0
    born: int = 0
    reassociated: int = 0
    redetected: int = 0
    withdrawn: int = 0
    evicted: int = 0
    rejected: int = 0
    lost: dict[str, int] = field(default_factory=dict)
    rescued: int = 0
    median_age_s: float = 0.0
    mass_loss: bool = False

    @property
    def lost_total(self) -> int:
        return int(sum(self.lost.values()))

    def as_values(self) -> dict[str, object]:
        """Key/value pairs for /diagnostics (losses as ``lost_<reason>``)."""
        out: dict[str, object] = {k: getattr(self, k) for k in ('live', 'stale', 'dormant', 'born', 'reassociated',
                                                                 'redetected', 'withdrawn', 'evicted',
                                                                 'rejected')}
        out = {f'landmarks_{k}': v for k, v in out.items()}
        out['tracks_lost'] = self.lost_total
        out['tracks_rescued'] = self.rescued
        out.update({f'lost_{k}': v for k, v in sorted(self.lost.items())})
        out['landmark_median_age_s'] = f'{self.median_age_s:.2f}'
        return out


class LandmarkTable:
    """Landmark ids, lifecycle and the track -> landmark map (module docstring)."""

    def __init__(self, views: int, patch: int, params: LandmarkParams = LandmarkParams()) -> None:
        self.params = params
        self._rows = ColumnTable(LANDMARK_COLUMNS, sizes={'views': views, 'patch': patch,
                                                          'looks': max(params.looks - 1, 1)})
        self._next_id = 0
        self._by_track: dict[int, int] = {}   # live track id -> landmark id

    def __len__(self) -> int:
        return len(self._rows)

    @property
    def ids(self) -> np.ndarray:
        return self._rows.ids

    def reset(self) -> None:
        """Forget every landmark; ids are never reused (the next one continues the count)."""
        self._rows.reset()
        self._by_track.clear()

    def _index(self, landmark_ids: np.ndarray) -> np.ndarray:
        ids = self._rows.ids
        if len(landmark_ids) and not len(ids):
            raise KeyError(f'unknown landmark ids {np.asarray(landmark_ids)[:5].tolist()}')
        order = np.argsort(ids, kind='stable')
        pos = order[np.minimum(np.searchsorted(ids[order], landmark_ids), max(len(ids) - 1, 0))]
        if len(landmark_ids) and (not len(ids) or (ids[pos] != landmark_ids).any()):
            raise KeyError(f'unknown landmark ids {np.setdiff1d(landmark_ids, ids)[:5].tolist()}')
        return pos

    def of_tracks(self, track_ids: np.ndarray) -> np.ndarray:
        """Landmark ids (N,) of live ``track_ids`` (N,)."""
        return np.array([self._by_track[int(t)] for t in track_ids], dtype=np.int64)

    def start(self, track_ids: np.ndarray, stamp_ns: int) -> np.ndarray:
        """New landmarks for ``track_ids`` (K,) born at ``stamp_ns``; their ids (K,)."""
        k = len(track_ids)
        ids = np.arange(self._next_id, self._next_id + k, dtype=np.int64)
        self._next_id += k
        self._rows.append(ids=ids, track=np.asarray(track_ids, np.int64), first_ns=np.full(k, stamp_ns, np.int64),
                          last_ns=np.full(k, stamp_ns, np.int64))
        self._by_track.update(zip(np.asarray(track_ids).tolist(), ids.tolist()))
        return ids

    def attach(self, track_ids: np.ndarray, landmark_ids: np.ndarray) -> None:
        """New ``track_ids`` (K,) continue existing, non-live ``landmark_ids`` (K,) (a re-association)."""
        pos = self._index(np.asarray(landmark_ids, np.int64))
        if (self._rows.track[pos] >= 0).any():
            raise ValueError('a live landmark cannot be given a second track')
        self._rows.track[pos] = track_ids
        self._by_track.update(zip(np.asarray(track_ids).tolist(), np.asarray(landmark_ids).tolist()))

    def lose(self, track_ids: np.ndarray, templates: np.ndarray, views: np.ndarray | None = None) -> np.ndarray:
        """The front end lost ``track_ids`` (L,) (``templates`` (L, V, s, s): their appearance, ``views``
        (L, V, 3, 3) the views they were taken in, default not known); their landmarks (L,) stop being live."""
        lm = np.array([self._by_track.pop(int(t)) for t in track_ids], dtype=np.int64)
        if len(lm):
            pos = self._index(lm)
            self._rows.track[pos] = -1
            self._rows.templates[pos] = templates
            self._rows.template_view[pos] = np.nan if views is None else views
        return lm

    def measured(self, landmark_ids: np.ndarray, stamp_ns: int, templates: np.ndarray,
                 views: np.ndarray | None = None) -> None:
        """``landmark_ids`` (M,) got a measurement at ``stamp_ns``; ``templates`` (M, V, s, s) their tracks'
        (``views`` (M, V, 3, 3): the views they were taken in, default not known)."""
        pos = self._index(np.asarray(landmark_ids, np.int64))
        self._rows.last_ns[pos] = stamp_ns
        self._rows.frames[pos] += 1
        self._rows.templates[pos] = templates
        self._rows.template_view[pos] = np.nan if views is None else views

    def looks_due(self, landmark_ids: np.ndarray) -> np.ndarray:
        """Mask (M,): which ``landmark_ids`` take a later look now (every ``looks_every`` measured frames)."""
        if self.params.looks < 2:
            return np.zeros(len(landmark_ids), bool)
        return self._rows.frames[self._index(np.asarray(landmark_ids, np.int64))] % self.params.looks_every == 0

    def add_looks(self, landmark_ids: np.ndarray, patches: np.ndarray) -> None:
        """``patches`` (M, V, s, s) of ``landmark_ids`` (M,) at their measured pixels become later looks, each
        replacing the landmark's oldest when all are taken (module docstring)."""
        if self.params.looks < 2 or not len(landmark_ids):
            return
        rows = self._index(np.asarray(landmark_ids, np.int64))
        slot = self._rows.looks_n[rows] % (self.params.looks - 1)
        self._rows.looks[rows, :, slot] = patches
        self._rows.looks_n[rows] += 1

    def appearance(self, landmark_ids: np.ndarray) -> np.ndarray:
        """Every template of ``landmark_ids`` (L,): (L, V, looks, s, s), the birth template first, then the later
        looks (all zero -- flat -- where not taken yet)."""
        pos = self._index(np.asarray(landmark_ids, np.int64))
        first = self._rows.templates[pos][:, :, None]
        if self.params.looks < 2:
            return first
        return np.concatenate([first, self._rows.looks[pos]], axis=2)

    def mark_published(self, landmark_ids: np.ndarray) -> None:
        self._rows.published[self._index(np.asarray(landmark_ids, np.int64))] = True

    def on_probation(self, landmark_ids: np.ndarray, min_frames: int) -> np.ndarray:
        """Mask: which ``landmark_ids`` were never published and have fewer than ``min_frames`` frames."""
        pos = self._index(np.asarray(landmark_ids, np.int64))
        return ~self._rows.published[pos] & (self._rows.frames[pos] < min_frames)

    def _age_s(self, stamp_ns: int) -> np.ndarray:
        return (stamp_ns - self._rows.last_ns) / 1e9

    def stale(self, stamp_ns: int) -> np.ndarray:
        """Ids of the lost landmarks still published at ``stamp_ns``."""
        return self._rows.ids[(self._rows.track < 0) & (self._age_s(stamp_ns) <= self.params.publish_lost_s)]

    def dormant(self, stamp_ns: int) -> np.ndarray:
        """Ids of the non-live landmarks a new track may continue (stale ones included)."""
        return self._rows.ids[(self._rows.track < 0) & (self._age_s(stamp_ns) <= self.params.retain_s)]

    def frames_of(self, landmark_ids: np.ndarray) -> np.ndarray:
        """Frames measured (M,) of ``landmark_ids`` (M,)."""
        return self._rows.frames[self._index(np.asarray(landmark_ids, np.int64))].copy()

    def first_ns(self, landmark_ids: np.ndarray) -> np.ndarray:
        return self._rows.first_ns[self._index(np.asarray(landmark_ids, np.int64))]

    def templates(self, landmark_ids: np.ndarray) -> np.ndarray:
        return self._rows.templates[self._index(np.asarray(landmark_ids, np.int64))]

    def template_views(self, landmark_ids: np.ndarray) -> np.ndarray:
        """(L, V, 3, 3): the views the templates were taken in (``vision.template_map``; NaN: not known)."""
        return self._rows.template_view[self._index(np.asarray(landmark_ids, np.int64))]

    def evict(self, landmark_ids: np.ndarray) -> None:
        """Forget these (non-live) landmarks."""
        drop = np.isin(self._rows.ids, landmark_ids) & (self._rows.track < 0)
        self._rows.keep(~drop)

    def expire(self, stamp_ns: int, *, reassociable_frames: int = 0) -> np.ndarray:
        """Evict what is too old, then the oldest non-live ones beyond ``max_landmarks``; the evicted ids.

        Landmarks with fewer than ``reassociable_frames`` frames, which nothing continues (the caller does
        not look for them), are evicted as soon as they are no longer published: keeping them would only
        cost memory and time."""
        idle_s = self._age_s(stamp_ns)
        lost = self._rows.track < 0
        old = lost & ((idle_s > self.params.retain_s) |
                      ((idle_s > self.params.publish_lost_s) & (self._rows.frames < reassociable_frames)))
        excess = len(self._rows) - int(old.sum()) - self.params.max_landmarks
        if excess > 0:
            idle = np.flatnonzero((self._rows.track < 0) & ~old)
            oldest = idle[np.argsort(self._rows.last_ns[idle], kind='stable')[:excess]]
            old[oldest] = True
        gone = self._rows.ids[old].copy()
        if len(gone):
            self._rows.keep(~old)
        return gone

    def counts(self, stamp_ns: int) -> tuple[int, int, int]:
        """(live, stale, dormant) now."""
        lost = self._rows.track < 0
        age = self._age_s(stamp_ns)
        stale = lost & (age <= self.params.publish_lost_s)
        return int((~lost).sum()), int(stale.sum()), int((lost & ~stale).sum())
