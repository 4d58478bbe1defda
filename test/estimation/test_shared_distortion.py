"""estimation.shared_distortion against synthetic frames whose shared field is known exactly."""
import numpy as np
import pytest

from wavy_triangulation.estimation.shared_distortion import (SharedDistortion, SharedDistortionParams,
                                                             fit_affine)

RNG = np.random.default_rng(11)
S = 1_000_000_000


def field(pixels: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a + (pixels - [320.0, 240.0]) @ b


def scene(n: int = 120):
    flat = np.stack([RNG.uniform(20, 620, n), RNG.uniform(20, 460, n)], axis=1)
    return flat


def test_the_affine_field_is_recovered_through_noise_and_outliers():
    flat = scene(200)
    a, b = np.array([6.0, -4.0]), np.array([[0.02, -0.01], [0.015, 0.03]])
    rest = RNG.normal(0, 2.0, flat.shape)
    rest[:15] += RNG.uniform(-60, 60, (15, 2))  # mis-tracked points
    px = flat + field(flat, a, b) + rest
    f = fit_affine(px, px - flat, SharedDistortionParams())
    probe = np.array([[50.0, 50.0], [600.0, 420.0], [320.0, 240.0]])
    # the field (up to 14 px) at the image corners: as plain least squares on the good points finds it, and
    # within 1 px of the exact one (the fit is in the distorted pixels, the field was made in the flat ones)
    good = np.c_[np.ones(185), px[15:] - px[15:].mean(axis=0)]
    ls = np.linalg.lstsq(good, (px - flat)[15:], rcond=None)[0]
    np.testing.assert_allclose(f.at(probe), ls[0] + (probe - px[15:].mean(axis=0)) @ ls[1:], atol=0.3)
    np.testing.assert_allclose(f.at(probe), field(probe, a, b), atol=1.0)
    assert f.weights[:15].mean() < 0.2 < f.weights[15:].mean()
    assert 1.5 < f.sigma < 2.6


def test_few_anchors_give_a_shift_then_nothing():
    flat = scene(8)
    px = flat + [3.0, 1.0]
    f = fit_affine(px, px - flat, SharedDistortionParams(min_anchors=12))
    np.testing.assert_allclose(f.coef[0], [3.0, 1.0], atol=1e-9)
    np.testing.assert_allclose(f.coef[1:], 0.0)
    assert fit_affine(px[:4], (px - flat)[:4], SharedDistortionParams()) is None


def _shifts(sd: SharedDistortion, px: np.ndarray, flat: np.ndarray, frames: int, points: np.ndarray | None = None,
            jac: np.ndarray | None = None):
    """``sd.shifts`` for landmarks 0.. with estimates whose pixels are ``flat`` (M, V, 2)."""
    m, views = flat.shape[:2]
    jac = np.zeros((m, views, 2, 3)) if jac is None else jac
    points = np.zeros((m, 3)) if points is None else points
    return sd.shifts(np.arange(m), px, flat, jac, points, np.full(m, frames))


def test_the_reference_follows_the_estimates_common_move():
    """Estimates that all move by 3 px to the right (and spread 1 %) over 10 frames: D(now) - D(t) is the
    field their residuals of frame t would have had against the estimates of now, -(their move since t)."""
    flat0 = scene(100)
    jac = np.zeros((100, 1, 2, 3))
    jac[:, 0, 0, 0] = jac[:, 0, 1, 1] = 1.0  # a point's x, y move its pixel one to one
    sd = SharedDistortion(1)
    refs = []
    for t in range(11):
        move = np.array([0.3, 0.0]) * t + 0.001 * t * (flat0 - [320.0, 240.0])
        points = np.c_[flat0 + move, np.zeros(100)]
        _shifts(sd, (flat0 + move)[:, None], (flat0 + move)[:, None], 50, points, jac)
        refs.append(sd.reference[0])
    probe = np.array([[100.0, 100.0], [500.0, 400.0]])
    at = lambda coef: coef[0] + probe @ coef[1:]  # noqa: E731
    for t in (0, 4):
        since = np.array([0.3, 0.0]) * (10 - t) + 0.001 * (10 - t) * (probe - [320.0, 240.0])
        np.testing.assert_allclose(at(refs[10]) - at(refs[t]), -since, atol=0.05)  # the ridge on B: 0.5 %


def test_a_landmark_gets_the_field_and_the_estimates_frame_by_frame():
    """Mature landmarks, exact estimates, a 4 px shared shift a frame plus a 1 px rest: the record of a
    frame is the shift (the rest is left), for a new landmark as for the anchors."""
    flat = scene(150)
    sd = SharedDistortion(2)
    for t in range(30):
        a = RNG.normal(0, 4.0, (2, 2))
        px = np.stack([flat + a[v] + RNG.normal(0, 1.0, flat.shape) for v in range(2)], axis=1)
        flat2 = np.stack([flat, flat], axis=1)
        flat2[-1] = np.nan  # the last one is new: no estimate yet
        frames = np.full(len(flat), 50)
        frames[-1] = 1
        out, fields = sd.shifts(np.arange(len(flat)), px, flat2, np.zeros((len(flat), 2, 2, 3)),
                                np.zeros((len(flat), 3)), frames)
        np.testing.assert_allclose(out[:-1].mean(axis=0), a, atol=0.35)
        assert np.std(out[:-1] - a[None], axis=0).max() < 0.35  # the field is one for all, the rest not in it
        np.testing.assert_allclose(out[-1], [fields[v].at(px[-1:, v])[0] for v in range(2)], atol=1e-9)


def test_an_anchor_is_corrected_by_the_field_of_the_others():
    """Leave-one-out through the hat matrix equals refitting without the anchor (same IRLS weights)."""
    n = 30
    flat = scene(n)
    px = flat + field(flat, np.array([4.0, -2.0]), np.array([[0.01, 0.0], [0.0, -0.02]])) + RNG.normal(0, 1.5, (n, 2))
    px[0] += [4.0, 0.0]  # an anchor off its estimate: its own residual must not correct it
    sd = SharedDistortion(1)
    out, (f,) = _shifts(sd, px[:, None], flat[:, None], 50)
    design = np.c_[np.ones(n), px - f.centre]
    ridge = np.diag([0.0, 100.0, 100.0]) * f.weights.sum() / n
    w = f.weights.copy()
    w[0] = 0.0
    coef = np.linalg.solve(design.T @ (design * w[:, None]) + ridge, (design * w[:, None]).T @ (px - flat))
    np.testing.assert_allclose(out[0, 0], design[0] @ coef, atol=1e-9)


def test_disabled_young_or_moved_away_records_no_field():
    flat = scene(50)
    px = (flat + [5.0, 5.0])[:, None]
    for sd, frames, corrected in ((SharedDistortion(1, SharedDistortionParams(enabled=False)), 50, True),
                                  (SharedDistortion(1), 2, True), (SharedDistortion(1), 50, False)):
        m = len(flat)
        out, fields = sd.shifts(np.arange(m), px, flat[:, None], np.zeros((m, 1, 2, 3)), np.zeros((m, 3)),
                                np.full(m, frames), corrected=corrected)
        assert np.isnan(out).all()  # nothing known of the field: not a field of zero
        assert fields == [None]


@pytest.mark.parametrize('kw', [{'min_frames': 0}, {'min_anchors': 3}, {'memory_s': 0.0}, {'tukey_c': -1.0}])
def test_parameters_are_validated(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        SharedDistortionParams(**kw)


def test_a_rig_that_moves_away_is_not_corrected_and_one_that_heaves_is() -> None:
    """rig_at: a buoy heaving 3 cm stays within max_rig_shift_m of its mean position and moves vertically
    only; a vehicle drifting 0.12 m/s is too fast from its third frame on; one that wanders slowly
    (1 cm/s) is stopped once 5 cm from its mean position."""
    heave, drift = SharedDistortion(2), SharedDistortion(2)
    stamps = (np.arange(300) * 1e9 / 30).astype(np.int64)
    t = stamps * 1e-9
    buoy = [heave.rig_at(np.array([0.0, 0.0, 0.03 * np.sin(2.83 * s)]), int(n)) for s, n in zip(t, stamps)]
    assert all(buoy)
    moving = [drift.rig_at(np.array([0.12 * s, 0.03 * s, 0.0]), int(n)) for s, n in zip(t, stamps)]
    assert moving[0] and not any(moving[3:])  # (no field is fitted before anchors have 6 frames anyway)
    slow = SharedDistortion(2)
    later = (np.arange(900) * 1e9 / 30).astype(np.int64)
    wander = [slow.rig_at(np.array([0.01 * n * 1e-9, 0.0, 0.0]), int(n)) for n in later]
    first_off = wander.index(False)
    assert 250 < first_off < 450 and not any(wander[first_off:])  # 5 cm from its mean after ~11 s


def _drive(corrected: bool, seed: int = 21):
    """A static rig, 60 landmarks from frame 0 and 60 born at frame 200, through a shared shift per view
    (AR(1), lag-1 0.9, 5 px) plus a 2 px local rest; the accumulator and the shared distortion driven as
    the pipeline drives them. Returns the errors (m) and box coverage of the old and of the young at the end."""
    from wavy_triangulation.estimation import DistortionModel
    from wavy_triangulation.estimation.synthetic_tracks import pool_rig, random_points
    from wavy_triangulation.estimation.track_accumulator import AccumulatorConfig, TrackAccumulator
    rng = np.random.default_rng(seed)
    cams = pool_rig()
    pts = random_points(np.random.default_rng(seed), cams, 120, heights=(1.0, 2.0))
    flat = np.stack([c.project(pts).pixels for c in cams], axis=1)
    frames, born = 240, 200
    shared = np.zeros((frames, 2, 2))
    shared[0] = rng.normal(0.0, 5.0, (2, 2))
    for t in range(1, frames):
        shared[t] = 0.9 * shared[t - 1] + np.sqrt(1 - 0.9 ** 2) * rng.normal(0.0, 5.0, (2, 2))
    acc = TrackAccumulator(cams, [DistortionModel.isotropic(float(np.hypot(5.0, 2.0)))] * 2,
                           AccumulatorConfig(lag1=0.9))
    sd = SharedDistortion(2)
    counts = np.zeros(120, dtype=np.int64)
    for t in range(frames):
        ids = np.arange(120) if t >= born else np.arange(60)
        px = flat[ids] + shared[t][None] + rng.normal(0.0, 2.0, (len(ids), 2, 2))
        if corrected:
            m = len(ids)
            lin = [np.full((m, 2, 2), np.nan), np.full((m, 2, 2, 3), np.nan), np.full((m, 3), np.nan)]
            known = acc.known(ids)
            if known.any():
                for a, b in zip(lin, acc.linearisation(ids[known])):
                    a[known] = b
            shifts, _ = sd.shifts(ids, px, *lin, counts[ids])
            acc.add_shifts(ids, shifts, np.ones((len(ids), 2), bool))
            acc.set_shift_reference(sd.reference)
        est = acc.update(ids, px, starts=pts[ids] if t in (0, born) else None)
        counts[ids] += 1
    err = np.linalg.norm(est.points - pts, axis=1)
    inside = ((pts >= est.box_min) & (pts <= est.box_max)).all(axis=1)
    return err[:60], err[60:], inside[:60].mean(), inside[60:].mean()


def test_the_young_are_helped_the_old_are_not_hurt_and_the_boxes_hold():
    """Against the truth, over 8 realisations of the sea (a common error is one sample per realisation:
    the old landmarks' boxes hold or not all together): the young (40 frames) take the old ones' view of
    the shared shift, so their error falls; the old, which share it, keep theirs; the boxes hold."""
    runs = [(_drive(False, seed), _drive(True, seed)) for seed in range(21, 29)]
    ratio = np.array([[np.median(c[g]) / np.median(r[g]) for g in (0, 1)] for r, c in runs])
    old, young = np.exp(np.log(ratio).mean(axis=0))
    assert young < 0.8 and old < 1.1, (old, young)  # 0.67 and 0.98 measured
    coverage = np.array([[c[2], c[3]] for _, c in runs]).mean(axis=0)
    assert (coverage >= 0.8).all(), coverage  # 0.84 and 0.99 (without the correction 0.88 and 1.0)
