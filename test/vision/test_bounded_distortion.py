"""Bounded-distortion consistency: a smooth displacement field with gross outliers."""
from __future__ import annotations

import numpy as np
import pytest

from wavy_triangulation.vision.bounded_distortion import (BoundedDistortionParams, bounded_distortion_filter,
                                                           delaunay_edges)

COV = np.array([np.diag([2.8 ** 2, 2.1 ** 2])] * 2)


def _field(rng: np.random.Generator, n: int, n_out: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    left = rng.uniform([20, 20], [620, 460], (n, 2))
    # smooth stereo map: disparity ~ 95 px with a gentle slant and a little vertical shear,
    # plus independent per-view Gaussian distortion (the loosest case for the bound)
    disp = np.column_stack([-95.0 + 0.03 * (left[:, 0] - 320) + 0.02 * (left[:, 1] - 240),
                            0.01 * (left[:, 0] - 320)])
    chol = np.linalg.cholesky(COV[0])
    right = left + disp + rng.standard_normal((n, 2)) @ chol.T - rng.standard_normal((n, 2)) @ chol.T
    outlier = np.zeros(n, dtype=bool)
    bad = rng.choice(n, n_out, replace=False)
    outlier[bad] = True
    ang = rng.uniform(0, 2 * np.pi, n_out)
    right[bad] += np.column_stack([np.cos(ang), np.sin(ang)]) * rng.uniform(40, 150, (n_out, 1))
    return left, right, outlier


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_outliers_removed_inliers_kept(seed: int) -> None:
    left, right, outlier = _field(np.random.default_rng(seed), 400, 25)
    keep = bounded_distortion_filter(left, right, COV)
    assert not keep[outlier].any(), f'{keep[outlier].sum()} outliers kept'
    assert keep[~outlier].mean() >= 0.95, f'only {keep[~outlier].mean():.3f} of inliers kept'


def test_a_clustered_wrong_mapping_is_removed() -> None:
    """A small clump of matches that agree with each other but not with their surroundings."""
    rng = np.random.default_rng(5)
    left, right, _ = _field(rng, 400, 0)
    clump = np.linalg.norm(left - [320, 240], axis=1) < 25
    right[clump] += [60.0, 0.0]  # e.g. a repeated texture matched one period off
    keep = bounded_distortion_filter(left, right, COV)
    assert clump.sum() >= 3 and not keep[clump].any()
    assert keep[~clump].mean() >= 0.95


def test_correlation_length_tightens_the_bound() -> None:
    rng = np.random.default_rng(6)
    left = rng.uniform([20, 20], [620, 460], (600, 2))

    def smooth(phase: np.ndarray) -> np.ndarray:  # a spatially smooth distortion field, ~2.8 px rms per axis
        k = 2 * np.pi / 300.0
        return 2.8 * np.column_stack([np.sin(k * left[:, 0] + phase[0]) * np.cos(k * left[:, 1] + phase[1]),
                                      np.cos(k * left[:, 0] + phase[2]) * np.sin(k * left[:, 1] + phase[3])]) * 2
    right = left + [-95.0, 0.0] + smooth(rng.uniform(0, 6, 4)) - smooth(rng.uniform(0, 6, 4))
    right[:10] += [20.0, 0.0]  # disparity errors within the independent-distortion noise
    loose = bounded_distortion_filter(left, right, COV)
    tight = bounded_distortion_filter(left, right, COV, BoundedDistortionParams(correlation_length_px=60.0))
    assert loose[:10].sum() > tight[:10].sum() and not tight[:10].any()
    assert tight[10:].mean() >= 0.95


def test_degenerate_inputs() -> None:
    assert bounded_distortion_filter(np.zeros((0, 2)), np.zeros((0, 2)), COV).shape == (0,)
    two = bounded_distortion_filter(np.array([[0.0, 0.0], [5.0, 5.0]]), np.array([[1.0, 0.0], [99.0, 5.0]]), COV)
    assert two.tolist() == [True, True]  # no graph to test
    line = np.column_stack([np.arange(10.0), np.arange(10.0)])
    assert delaunay_edges(line).shape == (0, 2)
    left = np.random.default_rng(7).uniform(0, 100, (20, 2))
    right = left + 5.0
    right[3, 0] = np.nan
    keep = bounded_distortion_filter(left, right, COV)
    assert not keep[3] and keep[np.arange(20) != 3].all()
    with pytest.raises(ValueError):
        bounded_distortion_filter(left, right[:5], COV)


@pytest.mark.parametrize('kwargs, field', [
    ({'quantile': 0.0}, 'quantile'), ({'gradient_limit': -0.1}, 'gradient_limit'),
    ({'correlation_length_px': 0.0}, 'correlation_length_px'), ({'localization_px': -1.0}, 'localization_px'),
    ({'max_rounds': 0}, 'max_rounds'),
])
def test_bad_params_name_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(ValueError, match=field):
        BoundedDistortionParams(**kwargs)
