"""The front end on the shipped pool bag, scored against the simulator's exact truth."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.bag.stereo_frames import stereo_frames
from wavy_triangulation.cli import main
from wavy_triangulation.estimation.distortion_model import DistortionModel
from wavy_triangulation.settings.settings import load_settings
from wavy_triangulation.sim.distorted_projection import project_through_surface
from wavy_triangulation.sim.pixel_truth import points_seen
from wavy_triangulation.sim.scenario import load_scenario
from wavy_triangulation.vision.front_end import FrontEnd, FrontEndParams

REPO = Path(__file__).resolve().parents[2]
FRAMES = 10


@pytest.fixture(scope='module')
def pool() -> tuple[list, list]:
    rig = load_settings(REPO / 'config' / 'pool_rig.yaml').rig
    frames = [f for f in stereo_frames(REPO / 'bags' / 'pool', rig) if len(f.lenses) == 2][:FRAMES]
    cams = rig.build_cameras(frames[0].lenses, surface_height=frames[0].surface_height)
    return [cams['left'], cams['right']], frames


def _front(cams: list) -> FrontEnd:
    return FrontEnd(cams, [DistortionModel(covariance=np.diag([9.0, 6.0]))] * 2, FrontEndParams(spawn_every=4))


@pytest.fixture(scope='module')
def run(pool: tuple[list, list]) -> list:
    cams, frames = pool
    fe = _front(cams)
    return [fe.process(f.images) for f in frames]


def test_tracks_are_born_matched_correctly_and_followed_to_their_true_pixels(pool: tuple[list, list],
                                                                            run: list) -> None:
    sc = load_scenario('pool')  # the bag was simulated from it: same waves, same targets
    frame0 = pool[1][0]
    offset = 0  # every paired frame of the bag, the first included, comes with both CameraInfos
    assert frame0.stamp_ns == 1_700_000_000_000_000_000 + int(round(offset * 1e9 / 30))
    born_at = {}
    for k, out in enumerate(run):
        for i in out.born:
            born_at[int(i)] = k
    assert len(born_at) >= 100
    first = run[0]
    t0 = sc.frame_time(offset)
    truth = [points_seen(cam, sc.surface, t0, sc.scene, first.pixels[:, v]) for v, cam in enumerate(sc.cameras)]
    same = np.linalg.norm(truth[0] - truth[1], axis=1) < 0.02
    assert same.mean() >= 0.95, f'{same.mean():.3f} of {len(same)} birth matches see the same point'
    errors = []
    for k in range(1, len(run)):
        out = run[k]
        rows = np.isin(first.ids, out.ids)
        idx = np.searchsorted(out.ids, first.ids[rows])
        for v, cam in enumerate(sc.cameras):
            true_px, ok = project_through_surface(cam, sc.surface, sc.frame_time(offset + k), truth[v][rows])
            err = np.linalg.norm(out.pixels[idx, v] - true_px, axis=1)
            errors.append(err[ok & same[rows]])
    err = np.concatenate(errors)
    assert err.size > 200 and np.median(err) < 1.0 and np.percentile(err, 95) < 3.0, \
        f'median {np.median(err):.2f} px, p95 {np.percentile(err, 95):.2f} px'


def test_ids_are_unique_and_stable(run: list) -> None:
    seen: dict[int, np.ndarray] = {}
    for out in run:
        assert len(set(out.ids.tolist())) == len(out.ids)
        for i, px in zip(out.ids, out.pixels):
            if int(i) in seen:
                assert np.linalg.norm(px - seen[int(i)], axis=1).max() < 40.0
            seen[int(i)] = px
    born = np.concatenate([o.born for o in run])
    assert len(set(born.tolist())) == len(born)


def test_a_track_that_jumps_to_another_point_is_aborted_or_found_again(pool: tuple[list, list]) -> None:
    """A silent 15 px LK jump in one view: the track is aborted, or the template search where the point must be
    (FrontEndParams.rescue) brings it back onto its own point -- never kept on the other one. The truth is the
    same front end run without the jump (deterministic: same ids, same pixels)."""
    cams, frames = pool
    fe, ref = _front(cams), _front(cams)
    for f in frames[:6]:
        fe.process(f.images)
        ref.process(f.images)
    rng = np.random.default_rng(0)
    victims = rng.choice(len(fe.ids), size=min(30, len(fe.ids)), replace=False)
    angle = rng.uniform(0, 2 * np.pi, len(victims))
    fe.pixels[victims, 0] += 15.0 * np.stack([np.cos(angle), np.sin(angle)], axis=1)  # a silent LK jump
    jumped = fe.ids[victims].copy()
    lost = set()
    for f in frames[6:8]:
        lost |= set(fe.process(f.images).lost.tolist())
        ref.process(f.images)
    kept = jumped[~np.isin(jumped, list(lost))]
    assert np.isin(kept, ref.ids).all()
    off = np.linalg.norm(fe.pixels[np.searchsorted(fe.ids, kept)] - ref.pixels[np.searchsorted(ref.ids, kept)],
                         axis=-1).max(axis=1)
    healed = int((off < 2.0).sum())
    assert len(jumped) == 30 and len(jumped) - len(kept) + healed >= 27, \
        f'{len(jumped) - len(kept)} aborted, {healed} back on their point, {len(kept) - healed} kept off it: {off}'


def test_bad_frames_create_or_move_nothing_and_are_reported(pool: tuple[list, list]) -> None:
    cams, frames = pool
    fe = _front(cams)
    fe.process(frames[0].images)
    fe.process(frames[1].images)
    ids, px = fe.ids.copy(), fe.pixels.copy()
    good = frames[2].images
    bad_frames = {
        'blank': [np.full_like(good[0], 120), good[1]],
        'black': [good[0], np.zeros_like(good[1])],
        'saturated': [np.full_like(good[0], 255), good[1]],
        'CameraInfo says': [good[0][:240, :320].copy(), good[1]],
        'frozen': [frames[1].images[0].copy(), good[1]],
        'not a non-empty': [None, good[1]],
    }
    for what, images in bad_frames.items():
        out = fe.process(images)
        assert any(what in p for p in out.problems), (what, out.problems)
        assert len(out.born) == 0 and np.array_equal(fe.ids, ids) and np.array_equal(fe.pixels, px)
    out = fe.process(frames[3].images)  # (good[1] was repeated above: it would now count as frozen)
    assert not out.problems and len(out.ids) > 0.7 * len(ids)


def test_learn_distortion_recovers_the_simulated_sigma(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    out = tmp_path / 'learned.yaml'
    assert main(['learn-distortion', str(REPO / 'bags' / 'static'), '--params', str(REPO / 'config' / 'pool_rig.yaml'),
                 '--output', str(out)]) == 0
    rig = load_settings(out).rig
    truth = np.array(json.loads((REPO / 'bags' / 'static' / 'ground_truth.json').read_text())['statistics']['sigma_px'])
    learned = np.array([c.distortion.sigma for c in rig.cameras])
    assert learned == pytest.approx(truth, rel=0.2), (learned, truth)
    assert 'static tracks' in capsys.readouterr().out


def test_seeded_tracks_get_fresh_ids_and_are_followed(pool: tuple[list, list]) -> None:
    cams, frames = pool
    sc = load_scenario('pool')
    fe = _front(cams)
    fe.process(frames[0].images)
    born = set(fe.ids.tolist())
    t = sc.frame_time(0)
    target = sc.scene.targets[0]
    pts = target.center + np.outer(np.linspace(-0.2, 0.2, 5), target.u_axis)
    px = np.stack([project_through_surface(cam, sc.surface, t, pts)[0] for cam in sc.cameras], axis=1)
    ids = fe.add_tracks(frames[0].images, px, pts)
    assert len(ids) == 5 and not born & set(ids.tolist()) and ids.min() > max(born)
    out = fe.process(frames[1].images)
    kept = np.isin(ids, out.ids)
    assert kept.sum() >= 4
    true1 = project_through_surface(sc.cameras[0], sc.surface, sc.frame_time(1), pts[kept])[0]
    rows = np.searchsorted(out.ids, ids[kept])
    assert np.median(np.linalg.norm(out.pixels[rows, 0] - true1, axis=1)) < 1.0


@pytest.mark.parametrize('worker', ['process', 'thread'])
def test_asynchronous_births_are_adopted_later_and_still_correct(pool: tuple[list, list], worker: str) -> None:
    import dataclasses
    import time as _time
    from concurrent.futures import wait as _wait

    cams, frames = pool
    sc = load_scenario('pool')
    params = dataclasses.replace(FrontEndParams(spawn_every=4), async_births=True, birth_worker=worker)
    if worker == 'process':
        from wavy_triangulation.vision import birth_worker
        assert birth_worker.warm_up().result(timeout=60) is True  # a live node starts it ~1 s before frames
    correct, born_frames = [], []
    with FrontEnd(cams, [DistortionModel(covariance=np.diag([9.0, 6.0]))] * 2, params) as fe:
        for k, f in enumerate(frames):
            out = fe.process(f.images)
            if len(out.born):
                born_frames.append(k)
                rows = np.isin(out.ids, out.born)
                t = sc.frame_time(k)
                a, b = (points_seen(cam, sc.surface, t, sc.scene, out.pixels[rows, v]) for v, cam in
                        enumerate(sc.cameras))
                correct.append(np.linalg.norm(a - b, axis=1) < 0.02)
            _time.sleep(0.05)  # a live frame period: the background matcher gets to finish ...
            if fe._births is not None:  # ... however loaded the machine (the suite runs on every core)
                _wait([fe._births[0]], timeout=60)
    assert born_frames and born_frames[0] >= 1  # nothing is born on the frame that asked for it
    ok = np.concatenate(correct)
    assert len(ok) >= 100 and ok.mean() >= 0.95, (len(ok), ok.mean())


def test_fed_estimates_drive_the_stereo_check(pool: tuple[list, list]) -> None:
    # the pipeline's estimator supplies the points: a track whose supplied flat pixels are
    # 25 px off in one view no longer fits its point and is aborted; the others are untouched
    cams, frames = pool
    fe = _front(cams)
    for f in frames[:3]:
        fe.process(f.images)
    flat = np.stack([cam.project(fe.points).pixels for cam in cams], axis=1)
    victims = fe.ids[:20].copy()
    flat[:20, 1] += [25.0, 0.0]
    fe.set_estimates(np.r_[fe.ids, 10**9], np.r_[fe.points, [[0.0, 0.0, 1.0]]],
                     np.r_[flat, np.zeros((1, 2, 2))])  # an unknown id is ignored
    out = fe.process(frames[3].images)
    assert np.isin(victims, out.lost).mean() >= 0.95
    rest = np.setdiff1d(out.lost, victims)
    assert len(rest) <= 0.05 * (len(fe.ids) + len(out.lost))


@pytest.mark.parametrize('cross_view', [False, True])
def test_the_right_view_is_measured_from_the_left_not_frozen_at_the_birth_match(pool: tuple[list, list],
                                                                               cross_view: bool) -> None:
    # the truth of a track is the point its left pixel saw at birth; its right pixel's error, averaged over
    # the track's frames, is what no number of frames removes: the birth match's error (~0.7 px here) when
    # the right view only follows its own birth patch, noise that averages out when it is matched afresh
    # from the left patch every frame (FrontEndParams.cross_view)
    import dataclasses
    cams, frames = pool
    sc = load_scenario('pool')
    params = dataclasses.replace(FrontEndParams(spawn_every=4), cross_view=cross_view)
    with FrontEnd(cams, [DistortionModel(covariance=np.diag([9.0, 6.0]))] * 2, params) as fe:
        first = fe.process(frames[0].images)
        seen = points_seen(sc.cameras[0], sc.surface, sc.frame_time(0), sc.scene, first.pixels[:, 0])
        total, count = np.zeros((len(first.ids), 2)), np.zeros(len(first.ids))
        for k in range(1, len(frames)):
            out = fe.process(frames[k].images)
            rows = np.flatnonzero(np.isin(first.ids, out.ids))
            true_px, ok = project_through_surface(sc.cameras[1], sc.surface, sc.frame_time(k), seen[rows])
            dev = out.pixels[np.searchsorted(out.ids, first.ids[rows]), 1] - true_px
            good = ok & np.isfinite(dev).all(axis=1)
            total[rows[good]] += dev[good]
            count[rows[good]] += 1
    long = count >= 8  # (the fixture's 10 frames: tracked through all 9 after the first)
    bias = np.median(np.linalg.norm(total[long] / count[long, None], axis=1))
    assert long.sum() >= 100
    if cross_view:  # (0.13 px measured)
        assert bias < 0.3, bias
    else:  # (0.70 px measured: the check that the test sees the bias at all)
        assert bias > 0.45, bias


def test_tracks_lk_cannot_follow_are_found_again_where_they_must_be(pool: tuple[list, list]) -> None:
    """LK cannot follow any track in the left view (its previous image made flat: no gradient): without the
    rescue every track is lost; with it (FrontEndParams.rescue) the birth-template search around each
    track's prediction finds most again, at the pixels of the same front end run on the untouched frames."""
    cams, frames = pool
    models = [DistortionModel(covariance=np.diag([9.0, 6.0]))] * 2
    fe, off, ref = (FrontEnd(cams, models, FrontEndParams(spawn_every=4, rescue=r)) for r in (True, False, True))
    for f in frames[:6]:
        for x in (fe, off, ref):
            x.process(f.images)
    for x in (fe, off):
        x._previous[0] = np.full_like(x._previous[0], 128)
    n, n_off = len(ref.ids), len(off.ids)
    assert np.array_equal(fe.ids, ref.ids)
    out, out_off, out_ref = (x.follow(frames[6].images) for x in (fe, off, ref))
    assert n >= 100 and len(out_off.lost) == n_off >= 100 and len(off.ids) == 0
    assert out.rescued >= 0.7 * n and len(fe.ids) >= 0.7 * n, (out.rescued, len(fe.ids), n)
    assert np.isin(fe.ids, ref.ids).all()
    err = np.linalg.norm(fe.pixels - ref.pixels[np.searchsorted(ref.ids, fe.ids)], axis=-1)
    assert np.median(err[:, 0]) < 0.3 and np.percentile(err[:, 0], 95) < 1.0, np.percentile(err[:, 0], [50, 95])
    assert out_ref.rescued <= 0.05 * n  # where LK can follow, it is LK that does


def test_the_alignment_made_in_the_view_threads_equals_the_one_made_after_lk(pool: tuple[list, list]) -> None:
    # _track_and_align aligns LK's pixels to the templates in each view's thread; _anchor must give exactly
    # what it gives aligning them itself, and align itself the rows whose pixel moved since (rescued ones)
    from wavy_triangulation.vision.front_end import _track_and_align
    cams, frames = pool
    fe = _front(cams)
    for f in frames[:4]:
        fe.process(f.images)
    images = frames[4].images
    done = [_track_and_align(*job) for job in fe._track_jobs(images)]
    new = np.stack([d[0].points for d in done], axis=1)
    rows = np.all([d[0].ok for d in done], axis=0)
    moved = np.flatnonzero(rows)[::7]  # as a rescue would: another pixel than LK's
    new[moved, 1] += 0.8
    with_pre, without = new.copy(), new.copy()
    sim_pre = fe._anchor(images, with_pre, rows, [d[1] for d in done])
    sim = fe._anchor(images, without, rows)
    assert rows.sum() >= 100 and len(moved) >= 10
    np.testing.assert_array_equal(sim_pre, sim)
    np.testing.assert_array_equal(with_pre, without)
    assert not np.array_equal(without, new)  # the alignment did move pixels
