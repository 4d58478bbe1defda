"""The pipeline follows Sigma_x online (estimation.online_distortion): from a prior 4x too small and 4x too
large (variance) it reaches the same statistics, near the sidecar's true ones, and the estimators use them."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.bag.stereo_frames import stereo_frames
from wavy_triangulation.outputs.encoders import DISTORTION_STATUS, distortion_diagnostics
from wavy_triangulation.outputs.typestore import TYPESTORE
from wavy_triangulation.pipeline import Pipeline
from wavy_triangulation.settings.parameter_file import read_parameter_file
from wavy_triangulation.settings.settings import settings_from_dotted

REPO = Path(__file__).resolve().parents[1]
BAG = REPO / 'bags' / 'pool'


def _true_sigma() -> np.ndarray:
    """The bag's true distortion sigma (V, 2) px: its sidecar's exact distorted minus flat pixels."""
    truth = json.loads((BAG / 'ground_truth.json').read_text())
    d = np.array(truth['distorted_pixels'], float) - np.array(truth['flat_pixels'], float)  # (F, V, P, 2)
    d = d - d.mean(axis=0, keepdims=True)
    return np.sqrt((d ** 2).mean(axis=(0, 2)))


def _settings(factor: float, **extra: object):
    dotted = dict(read_parameter_file(REPO / 'config' / 'pool_rig.yaml'))
    sd = _true_sigma()
    for v, cam in enumerate(('left', 'right')):
        dotted[f'{cam}.distortion.covariance'] = [float(x) for x in np.diag(factor * sd[v] ** 2).reshape(-1)]
    dotted.update(extra)
    return settings_from_dotted(dotted)


@pytest.fixture(scope='module')
def runs() -> dict[float, list]:
    out = {}
    for factor in (0.25, 4.0):
        s = _settings(factor)
        with Pipeline(s.rig, s.pipeline) as p:
            frames = stereo_frames(BAG, s.rig, slop_ns=s.pairing.slop_ns, queue_size=s.pairing.queue_size,
                                   jump_ns=s.pairing.jump_ns, pressure_topic=s.pressure_topic)
            ests = [p.process(f) for f in frames]
            out[factor] = [ests, [m.covariance.copy() for m in p.models],
                           p.front_end.matcher.gate.covariances.copy(), p.front_end.params.lag1]
    return out


def test_from_either_wrong_prior_it_reaches_the_same_statistics_near_the_truth(runs: dict) -> None:
    small, large = (runs[f][0][-1].distortion for f in (0.25, 4.0))
    # both started a factor 2 from the truth (sigma), on opposite sides: they now agree within 25 %
    assert np.abs(np.log(small.sigma / large.sigma)).max() < np.log(1.25)
    # ... and each is nearer the truth than half-way (in log) from its prior: the tracked pixels' scatter
    # about the estimates is the distortion plus the tracker's own error, so not the truth exactly
    truth = _true_sigma()
    for stats in (small, large):
        assert np.abs(np.log(stats.sigma / truth)).max() < 0.5 * np.log(2.0)
    assert ((small.lag1 > 0.3) & (small.lag1 < 0.8)).all()  # the scene's lag-1 is ~0.55


def test_the_estimators_weigh_with_what_was_learnt(runs: dict) -> None:
    for factor in (0.25, 4.0):
        ests, models, gate, lag1 = runs[factor]
        learnt = ests[-1].distortion
        # within the tolerance at which new statistics are handed on (3 % in sigma)
        sd = np.sqrt(np.einsum('vii->vi', np.stack(models)))
        assert np.abs(sd / learnt.sigma - 1.0).max() < 0.04
        # the gates allow for the prior being off while it still weighs (gate_covariance), never less
        wide = np.sqrt(np.einsum('vii->vi', learnt.gate_covariance(4.0)))[:2]
        assert np.abs(np.sqrt(np.einsum('vii->vi', gate)) / wide - 1.0).max() < 0.04
        assert (np.einsum('vii->vi', gate) >= 0.99 * np.einsum('vii->vi', np.stack(models)[:2])).all()
        assert abs(lag1 - float(np.mean(learnt.lag1))) < 0.04


def test_before_the_landmarks_are_mature_the_prior_stands(runs: dict) -> None:
    ests = runs[4.0][0]
    prior = np.sqrt(4.0) * _true_sigma()
    np.testing.assert_allclose(ests[5].distortion.sigma, prior, rtol=1e-9)  # 6 frames: no landmark has 10


def test_off_it_keeps_the_parameter_files_values() -> None:
    s = _settings(4.0, **{'distortion.online': False})
    with Pipeline(s.rig, s.pipeline) as p:
        for f in list(stereo_frames(BAG, s.rig))[:15]:
            est = p.process(f)
        assert p.online is None and est.distortion is None
        np.testing.assert_allclose(np.sqrt(np.einsum('vii->vi', np.stack([m.covariance for m in p.models]))),
                                   2.0 * _true_sigma(), rtol=1e-9)


def test_the_statistics_go_to_diagnostics(runs: dict) -> None:
    stats = runs[0.25][0][-1].distortion
    msg = TYPESTORE.deserialize_cdr(distortion_diagnostics(stats, stamp_ns=5, cameras=['left', 'right']),
                                    'diagnostic_msgs/msg/DiagnosticArray')
    status = msg.status[0]
    assert status.name == DISTORTION_STATUS and status.level == 0
    values = {kv.key: float(kv.value) for kv in status.values}
    np.testing.assert_allclose(values['right.sigma_x_px'], stats.sigma[1, 0], rtol=1e-3)
    np.testing.assert_allclose(values['left.lag1'], stats.lag1[0], rtol=1e-3)


SHAPE = [round(0.5 + 0.1 * k, 2) for k in range(12)]  # a file's shape: 0.5 at the top left ... 1.6 bottom right


def test_the_files_shape_is_held_when_not_followed_and_is_the_prior_when_followed() -> None:
    shape = {'left.distortion.shape': SHAPE, 'right.distortion.shape': SHAPE[::-1]}
    for extra, followed in (({'distortion.online': False}, False), ({'distortion.online_shape': False}, False),
                            ({}, True)):
        s = _settings(1.0, **shape, **extra)
        with Pipeline(s.rig, s.pipeline) as p:
            for f in list(stereo_frames(BAG, s.rig))[:12]:
                est = p.process(f)
            held = p.accumulator._shape
            assert held is not None
            if not followed:  # the file's ratios, exactly, in the accumulator's
                np.testing.assert_array_equal(held.ratios[0].reshape(-1), SHAPE)
                np.testing.assert_array_equal(held.ratios[1].reshape(-1), SHAPE[::-1])
            else:  # the online estimate started from them: after 12 frames, still near them
                ratios = est.distortion.shape.ratios
                assert np.corrcoef(ratios[0].reshape(-1), SHAPE)[0, 1] > 0.8
                assert np.corrcoef(ratios[1].reshape(-1), SHAPE[::-1])[0, 1] > 0.8


def test_a_shape_of_the_wrong_length_is_refused() -> None:
    from wavy_triangulation.errors import ParameterError

    with pytest.raises(ParameterError, match='left.distortion.shape must be'):
        _settings(1.0, **{'left.distortion.shape': [1.0] * 5})
    with pytest.raises(ParameterError, match='right.distortion.shape must be'):
        _settings(1.0, **{'right.distortion.shape': [1.0] * 11 + [0.0]})
