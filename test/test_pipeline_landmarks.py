"""The pipeline's landmarks over a rendered scene, against the scene's truth.

A small, short pool-like scene with strong waves (320x240, f = 250 px, 120 frames at 30 Hz, 7 cm peak
to peak: sigma ~ 4 x 3 px) is rendered once for the module and replayed through one pipeline; the
truth of a track is the scene point its first left-view pixel sees (``sim.pixel_truth.points_seen``,
as ``report.ground_truth`` does). Into the replay go, at known frames, a black frame (refused by the
frame check), a 2 s gap (the tracks end as stale) and, last, a frame of another view (most tracks lost
at once)."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

from wavy_triangulation.frames.stereo_frame import StereoFrame
from wavy_triangulation.pipeline import FrameEstimates, Pipeline, PipelineParams
from wavy_triangulation.settings.parameter_file import read_parameter_file
from wavy_triangulation.settings.settings import settings_from_dotted
from wavy_triangulation.sim.pixel_truth import points_seen
from wavy_triangulation.sim.renderer import RayCache, RenderSettings, render
from wavy_triangulation.sim.scenario import Scenario, scenario_from_spec

REPO = Path(__file__).resolve().parents[1]
FRAMES = 120
FPS = 30.0
START_NS = 1_700_000_000_000_000_000
PERIOD_NS = int(round(1e9 / FPS))
BLACK_AFTER = (40, 70)   # a black frame half a period after these frames
GAP_BEFORE = 90          # frames from here on come 2 s late: the live tracks end as stale
GAP_NS = 2_000_000_000
SPEC = {
    'name': 'landmarks', 'fps': FPS, 'frames': FRAMES,
    'rig': {'cameras': 2, 'baseline': 0.275, 'depth': 0.15, 'focal_px': 250.0, 'size': [320, 240],
            'housing': {'distances': [0.005, 0.008], 'indices': [1.0, 1.49, 1.333]}},
    'waves': {'mode': 'spectral', 'wind_speed': 2.5, 'peak_to_peak': 0.07, 'seed': 1},
    'targets': [{'center': [-0.15, 0.0, 1.45], 'size': [0.9, 0.9], 'texture': 'grace_hopper.jpg'},
                {'center': [0.35, 0.1, 1.8], 'size': [0.8, 0.8], 'texture': 'grace_hopper.jpg'}],
}
# Sigma_x of this scene (px^2, both views alike within 20 %): the covariance of the exact distorted minus
# flat pixels of 3x3 points per target over every third frame (``distorted_projection``), rounded
SIGMA = [17.0, 0.0, 0.0, 8.5]


def stamp(f: int) -> int:
    return START_NS + f * PERIOD_NS + (GAP_NS if f >= GAP_BEFORE else 0)


@dataclasses.dataclass
class Replay:
    """What the replay gave, frame by frame (index = rendered frame; black frames apart)."""

    scenario: Scenario
    images: np.ndarray                 # (F, V, H, W)
    outputs: list[FrameEstimates]
    tracks: list[np.ndarray]           # the front end's live track ids after each frame
    table: list[np.ndarray]            # the landmark table's ids after each frame
    black: dict[int, tuple[FrameEstimates, FrameEstimates]]  # after frame f: (frame f's output, the black one's)
    foreign: FrameEstimates            # the other view's frame, after the last one


def _render(sc: Scenario) -> np.ndarray:
    rng, caches = np.random.default_rng(0), [RayCache() for _ in sc.cameras]
    settings = RenderSettings(supersample=1)  # 2x2 supersampling costs 4x the time and changes none of this
    return np.array([[render(cam, sc.surface, sc.frame_time(f), sc.scene_at(f), settings, rng, cache)
                      for cam, cache in zip(sc.cameras, caches)] for f in range(sc.frames)])


@pytest.fixture(scope='module')
def replay() -> Replay:
    sc = scenario_from_spec(SPEC)
    images = _render(sc)  # 10-20 s on 2 shared cores
    values = read_parameter_file(REPO / 'config' / 'pool_rig.yaml')
    values.update({f'{c}.distortion.covariance': SIGMA for c in ('left', 'right')})
    settings = settings_from_dotted(values)
    lenses = {'left': sc.cameras[0].lens, 'right': sc.cameras[1].lens}

    def frame(imgs: list[np.ndarray], at: int) -> StereoFrame:
        return StereoFrame([at, at + 3_000_000], imgs, lenses, 0.15)

    outputs, tracks, table, black = [], [], [], {}
    with Pipeline(settings.rig, settings.pipeline) as p:
        for f in range(FRAMES):
            outputs.append(p.process(frame(list(images[f]), stamp(f))))
            tracks.append(p.front_end.ids.copy())
            table.append(p.landmarks.ids.copy())
            if f in BLACK_AFTER:
                dark = [np.zeros_like(im) for im in images[f]]
                black[f] = (outputs[-1], p.process(frame(dark, stamp(f) + PERIOD_NS // 2)))
        # another view of the world: the last frame upside down (it passes the frame check)
        other = [cv2.flip(im, -1) for im in images[-1]]
        foreign = p.process(frame(other, stamp(FRAMES - 1) + PERIOD_NS))
    return Replay(sc, images, outputs, tracks, table, black, foreign)


def birth_truth(r: Replay) -> tuple[dict[int, np.ndarray], dict[int, int], dict[int, list[int]]]:
    """Per track: the true point of its first left pixel, and its landmark; per landmark its tracks in order."""
    sc = r.scenario
    truth: dict[int, np.ndarray] = {}
    landmark: dict[int, int] = {}
    feeds: dict[int, list[int]] = {}
    for f, (est, ids) in enumerate(zip(r.outputs, r.tracks)):
        new = np.array([int(t) not in truth for t in ids], bool)
        if not new.any():
            continue
        seen = points_seen(sc.cameras[0], sc.surface, sc.frame_time(f), sc.scene_at(f), est.track_pixels[new, 0])
        for t, lm, x in zip(ids[new], est.track_ids[new], seen):
            truth[int(t)], landmark[int(t)] = x, int(lm)
            feeds.setdefault(int(lm), []).append(int(t))
    return truth, landmark, feeds


def track_frames(r: Replay) -> tuple[dict[int, int], dict[int, int]]:
    """First and last frame each track was live in."""
    first: dict[int, int] = {}
    last: dict[int, int] = {}
    for f, ids in enumerate(r.tracks):
        for t in ids.tolist():
            first.setdefault(t, f)
            last[t] = f
    return first, last


def continuation_kinds(r: Replay) -> dict[int, str]:
    """'birth' or 'redetect' per track: a frame's new tracks are its re-detections, then its births
    (``Pipeline._redetect`` adds them before the front end's births, with the lower ids)."""
    kind: dict[int, str] = {}
    for f, (est, ids) in enumerate(zip(r.outputs, r.tracks)):
        new = sorted(t for t in ids.tolist() if t not in kind)
        m = est.landmarks.redetected
        kind.update({t: 'redetect' for t in new[:m]})
        kind.update({t: 'birth' for t in new[m:]})
    return kind


def test_the_scene_is_what_the_tests_need(replay: Replay) -> None:
    # many tracks lost and continued, with births and re-detections each frame or so
    counts = [o.landmarks for o in replay.outputs]
    # births where a lost landmark must be are withdrawn (or, with landmarks.reassociate, continue it)
    assert sum(c.reassociated + c.withdrawn for c in counts) > 50 and sum(c.redetected for c in counts) > 200
    assert sum(c.lost_total for c in counts[:GAP_BEFORE]) > 500
    assert all(o.measured for o in replay.outputs) and min(o.tracks_alive for o in replay.outputs[1:]) > 15


def test_landmarks_outlive_their_tracks(replay: Replay) -> None:
    _, _, feeds = birth_truth(replay)
    first, last = track_frames(replay)
    published: dict[int, list[int]] = {}
    for f, o in enumerate(replay.outputs):
        for i in o.ids.tolist():
            published.setdefault(i, []).append(f)
    longer = [lm for lm, frames in published.items()
              if frames[-1] - frames[0] + 1 > max(last[t] - first[t] + 1 for t in feeds[lm])]
    assert len(longer) > 50, len(longer)  # published over a span no single track of theirs lived
    assert sum(len(ts) > 1 for ts in feeds.values()) > 50  # fed by several tracks, one id
    # the published landmarks' median age is the time since their first track's birth
    for f in (30, 60, GAP_BEFORE - 1, FRAMES - 1):
        o = replay.outputs[f]
        born = np.array([stamp(first[feeds[int(i)][0]]) for i in o.ids])
        assert o.landmarks.median_age_s == pytest.approx(np.median((stamp(f) - born) / 1e9), abs=1e-9)
    # (the frames before a birth round: the live tracks are as old as they get)
    at = (34, 64, GAP_BEFORE - 1)
    ages = [replay.outputs[f].landmarks.median_age_s for f in at]
    track_ages = [np.median([f - first[t] for t in replay.tracks[f].tolist()]) / FPS for f in at]
    assert all(a > 2 * t for a, t in zip(ages, track_ages)), (ages, track_ages)


def test_a_stale_landmarks_estimate_is_unchanged_while_stale(replay: Replay) -> None:
    columns = ('points', 'box_min', 'box_max', 'covariance', 'n_frames', 'status')
    runs = 0
    changed = {c: 0 for c in columns}
    changed_since_live = {c: 0 for c in columns if c != 'status'}  # a loss sets EstimateStatus.LOST
    last_live: dict[int, dict] = {}
    previous: dict[int, dict] = {}  # landmark -> its row in the previous frame, when stale there
    for o in replay.outputs[:GAP_BEFORE]:
        live = set(o.track_ids.tolist())
        now = {}
        for k, i in enumerate(o.ids.tolist()):
            row = {c: getattr(o, c)[k] for c in columns}
            if i in live:
                last_live[i] = row
                continue
            now[i] = row
            if i in previous:
                changed.update({c: changed[c] + (not np.array_equal(row[c], previous[i][c])) for c in columns})
            else:
                runs += 1
                if i in last_live:
                    changed_since_live.update({c: changed_since_live[c] + (not np.array_equal(
                        row[c], last_live[i][c])) for c in changed_since_live})
        previous = now
    assert runs > 200
    assert not any(changed.values()) and not any(changed_since_live.values()), (runs, changed, changed_since_live)


def test_continued_landmarks_keep_their_truth_point(replay: Replay) -> None:
    # a track that continues a landmark (a birth re-associated with it, or a re-detection) sees the
    # landmark's point: within 4 cm (~5 px at 1.45 m, half the birth cells' spacing) of what the
    # landmark's first track was born on
    truth, _, feeds = birth_truth(replay)
    kind = continuation_kinds(replay)
    wrong = {'birth': [], 'redetect': []}
    for lm, ts in feeds.items():
        if not np.isfinite(truth[ts[0]]).all():
            continue
        for t in ts[1:]:
            if np.isfinite(truth[t]).all():
                wrong[kind[t]].append(np.linalg.norm(truth[t] - truth[ts[0]]) > 0.04)
    rates = {k: (float(np.mean(v)) if v else 0.0, len(v)) for k, v in wrong.items()}
    # (bench/long_horizon.py measures the target on long scenes; this guards the mechanism)
    # by default births never continue a landmark (landmarks.reassociate off: only unambiguous re-detections do)
    assert rates['birth'][1] == 0 and rates['redetect'][1] > 200, rates
    # (1-2 % here at 320x240 where 4 cm is ~5 px, with ~500-1000 continuations: +-0.6 % of binomial noise;
    # the full-size 600-frame paper scene gives 0.1 % at the bench's 1.5 %-of-range criterion)
    assert rates['redetect'][0] <= 0.03, f'wrong continuations (rate, n): {rates}'


def test_lost_tracks_leave_their_landmarks_published(replay: Replay) -> None:
    # every frame publishes, besides the landmarks tracked now, stale ones no track follows (and only those)
    for f in range(30, GAP_BEFORE):
        o = replay.outputs[f]
        stale = np.setdiff1d(o.ids, o.track_ids)
        assert len(stale) and len(stale) == o.landmarks.stale and len(o) == o.landmarks.stale + len(
            np.intersect1d(o.ids, o.track_ids)), f


def test_a_frame_refused_by_the_frame_check_changes_nothing(replay: Replay) -> None:
    for f, (before, black) in replay.black.items():
        assert not black.measured and any('black frame' in m for m in black.problems)
        for c in ('ids', 'points', 'box_min', 'box_max', 'covariance', 'n_frames', 'status', 'track_ids',
                  'track_pixels'):
            np.testing.assert_array_equal(getattr(black, c), getattr(before, c), err_msg=f'{c} after frame {f}')
        a, b = before.landmarks, black.landmarks
        assert (a.live, a.stale, a.dormant) == (b.live, b.stale, b.dormant)
        assert not (b.born or b.reassociated or b.redetected or b.lost)
        # and the next frame is tracked from where the last measured one left the tracks
        nxt = replay.outputs[f + 1]
        assert len(np.intersect1d(nxt.track_ids, before.track_ids)) > 0.5 * before.tracks_alive


def test_ending_stale_tracks_keeps_their_landmarks(replay: Replay) -> None:
    g = GAP_BEFORE
    out = replay.outputs[g]
    n = replay.outputs[g - 1].tracks_alive
    assert any(f'{n} stale tracks ended' in m for m in out.problems), out.problems
    assert not np.intersect1d(replay.tracks[g], replay.tracks[g - 1]).size  # every track ended
    frames_of = {int(i): int(n) for o in replay.outputs[:g] for i, n in zip(o.ids, o.n_frames)}
    # every landmark published that re-detection can continue (PipelineParams.redetect_min_frames frames) is kept;
    # younger ones are evicted once no longer published (nothing could continue them)
    ever_published = {i for i, n in frames_of.items() if n >= PipelineParams().redetect_min_frames}
    kept = set(replay.table[g - 1].tolist()) & ever_published
    assert len(kept) > 50 and kept <= set(replay.table[g].tolist())  # nothing published is forgotten
    # new tracks continue them: the same ids, published again within a few frames
    continued = set(np.concatenate([o.track_ids for o in replay.outputs[g:g + 10]]).tolist()) & kept
    assert len(continued) > 40, len(continued)
    assert len(set(replay.outputs[g + 9].ids.tolist()) & kept) > 40


def test_births_lost_on_probation_are_evicted_and_never_published(replay: Replay) -> None:
    # a landmark whose only track is lost before it was published or measured min_frames times is
    # forgotten at once (landmark_table: a birth failing its first frames never corrupts anything)
    first, _ = track_frames(replay)
    min_frames = 3  # the pool rig file's
    published: set[int] = set()
    rejected_total = 0
    for f in range(1, GAP_BEFORE):
        prev, out = replay.outputs[f - 1], replay.outputs[f]
        published |= set(prev.ids.tolist())
        lm = dict(zip(replay.tracks[f - 1].tolist(), prev.track_ids.tolist()))
        lost = np.setdiff1d(replay.tracks[f - 1], replay.tracks[f]).tolist()
        doomed = {lm[t] for t in lost if lm[t] not in published and f - first[t] < min_frames}
        assert out.landmarks.rejected == len(doomed), f
        assert not doomed & set(replay.table[f].tolist()), f
        assert not doomed & set(np.concatenate([o.ids for o in replay.outputs[f:]]).tolist()), f
        rejected_total += len(doomed)
    assert rejected_total > 100


def test_most_tracks_lost_at_once_is_a_warning_naming_the_reasons(replay: Replay) -> None:
    last, out = replay.outputs[-1], replay.foreign
    before = last.tracks_alive
    c = out.landmarks
    assert c.mass_loss and c.lost_total > 0.5 * before
    why = ', '.join(f'{k} {v}' for k, v in sorted(c.lost.items(), key=lambda kv: -kv[1]))
    # (the tracks of newborns on probation are lost too, but they are rejected births, not established)
    established = before - c.rejected
    assert f'{c.lost_total - c.rejected} of {established} established tracks lost in one frame (all losses: {why})' \
        in out.problems
    assert set(c.lost) <= {'lost_flow', 'fb', 'appearance', 'out_of_image', 'step', 'stereo', 'cross_view'}
    # nothing new is published from the foreign frame; what is published is what was known
    assert set(out.ids.tolist()) <= set(last.ids.tolist())
    row = {i: k for k, i in enumerate(last.ids.tolist())}
    np.testing.assert_array_equal(out.points, last.points[[row[i] for i in out.ids.tolist()]])


def test_births_dying_young_are_not_a_mass_loss(replay: Replay) -> None:
    # on this undisturbed static scene the established tracks (their landmark off probation) are never
    # lost more than the warning's 30 % at once; the newborns of a birth round often are (probation)
    first, _ = track_frames(replay)
    published = set()
    false_alarms = []
    for f in range(1, GAP_BEFORE):
        prev, out = replay.outputs[f - 1], replay.outputs[f]
        published |= set(prev.ids.tolist())
        lost = np.setdiff1d(replay.tracks[f - 1], replay.tracks[f])
        lm = dict(zip(replay.tracks[f - 1].tolist(), prev.track_ids.tolist()))
        established = [t for t in replay.tracks[f - 1].tolist() if lm[t] in published or f - first[t] >= 3]
        share = np.isin(lost, established).sum() / max(len(established), 1)
        if out.landmarks.mass_loss and share <= 0.3:
            false_alarms.append((f, len(lost), len(replay.tracks[f - 1]), out.landmarks.rejected, round(share, 2)))
    assert not false_alarms, f'(frame, lost, before, rejected on probation, established share lost): {false_alarms}'
