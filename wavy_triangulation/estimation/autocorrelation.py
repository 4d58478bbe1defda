"""Temporal correlation of the distortion and the effective number of frames.

Alterman §5: distortions are correlated in time (lag-1 ~ 0.6, correlation time
~ 9 frames at 30 fps), while eq. (19)/(22) multiply per-frame likelihoods as if
independent, which shrinks the uncertainty set too fast. The variance of a mean
of ``n`` stationary samples with autocorrelation ``rho_k`` is ``sigma^2 / n``
times the variance inflation factor (Priestley 1981, eq. 5.3.5)

    VIF(n) = 1 + 2 sum_{k=1}^{n-1} (1 - k/n) rho_k,     n_eff = n / VIF(n),

so widening the Fisher information of a track by ``1 / VIF`` restores the
nominal coverage of its box. :func:`pooled_autocorrelation` (the batch
estimator's) estimates ``rho_k`` from the tracks' own residuals, pooled over
tracks, truncated at the first non-positive lag (Geyer's initial positive
sequence), and corrected for the bias of removing each track's fitted mean
(``E[rho_hat_k] ~ rho_k - VIF(n)/n``), which is large for short tracks and
solved self-consistently.

Live tracks (:func:`shrunk_autocorrelation`, the track accumulator's) start with a few
frames each, too few to estimate ``rho_k`` from; there the prior ``rho_k = lag1^k``
(:func:`ar1_autocorrelation`: the AR(1) lag-1 that ``learn-distortion`` measured, or
the table's default) is used, and the pooled data take over as they grow, by the
posterior mean of a Bayesian linear model: the exact expectation of every pooled
lagged product of mean-removed residuals is linear in ``rho`` (whatever the mix of
track lengths), the prior is Gaussian about ``lag1^k`` (an uncertain lag-1 plus
departures from the AR(1) shape), so the posterior mean is one small linear solve
(ridge regression towards the prior).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def pooled_autocorrelation(residuals: np.ndarray, *, max_lag: int, variance: np.ndarray | float | None = None,
                           mean_length: float | None = None) -> tuple[np.ndarray, float]:
    """Bias-corrected autocorrelation ``rho_0..rho_max_lag`` pooled over tracks and axes.

    Args:
        residuals: (T, F, 2) residuals ``x(t) - x_flat(A_hat)`` of T tracks over
            F frames (NaN = missing), already whitened or in pixels.
        max_lag: largest lag estimated (clipped to F - 1).
        variance: optional known marginal variance (scalar or (2,)), e.g. the
            learned ``Sigma_x`` diagonal; estimated from the data when None.
        mean_length: number of frames each residual's mean was removed over,
            when that differs from the F frames given (e.g. a recent window of
            a longer track); default: the tracks' own lengths.

    Returns:
        ``(rho (max_lag+1,), mean_length)``; rho[0] = 1, entries after the
        first non-positive lag are 0.
    """
    r = np.asarray(residuals, dtype=np.float64)
    if r.ndim != 3 or r.shape[-1] != 2:
        raise ValueError(f'residuals must have shape (T, F, 2), got {r.shape}')
    n_frames = r.shape[1]
    max_lag = int(min(max_lag, n_frames - 1))
    ok = np.isfinite(r).all(axis=-1)
    lengths = ok.sum(axis=1)
    use = lengths >= 3
    if not use.any() or max_lag < 1:
        return np.array([1.0] + [0.0] * max(max_lag, 0)), float(lengths.mean() if lengths.size else 0.0)
    r = np.where(ok[..., None], r, 0.0)[use]
    ok = ok[use]
    if variance is None:
        var = np.sum(r * r, axis=(0, 1)) / max(int(ok.sum()), 1)
    else:
        var = np.broadcast_to(np.asarray(variance, dtype=np.float64), (2,))
    # one contiguous sequence per track and axis: full reductions are fast
    seq = r.transpose(0, 2, 1).reshape(-1, n_frames) / np.sqrt(np.repeat(var[None], len(r), axis=0).reshape(-1, 1))
    both_ok = np.repeat(ok, 2, axis=0)
    # lagged products of every sequence at once, by FFT (Wiener-Khinchin): sum_t s_t s_{t+k}
    # and the count of pairs where both frames exist, zero-padded against wrap-around
    size = 1 << int(np.ceil(np.log2(2 * n_frames)))
    spec = np.fft.rfft(np.stack([seq, both_ok.astype(np.float64)]), n=size, axis=-1)
    lagged = np.fft.irfft(spec * spec.conj(), n=size, axis=-1)[..., :max_lag + 1].sum(axis=1)
    pairs = np.rint(lagged[1])
    gamma = lagged[0] / np.maximum(pairs, 1.0)
    raw = gamma / gamma[0] if variance is None else gamma
    mean_len = float(ok.sum(axis=1).mean()) if mean_length is None else float(mean_length)
    # Lags from the first non-positive raw estimate on are dropped (initial
    # positive sequence); correcting them too would feed the correction back
    # into itself through VIF and diverge for long windows.
    support = _truncate(raw) != 0.0
    rho = np.where(support, raw, 0.0)
    for _ in range(50):  # self-consistent mean-removal bias correction
        vif = variance_inflation(rho, mean_len)
        bias = (1.0 - raw) * vif / mean_len if variance is None else vif / mean_len
        rho_new = np.where(support, np.clip(raw + bias, -1.0, 1.0), 0.0)
        rho_new[0] = 1.0
        if np.allclose(rho_new, rho, atol=1e-7):
            rho = rho_new
            break
        rho = rho_new
    return rho, mean_len


def _truncate(rho: np.ndarray) -> np.ndarray:
    """Zero every lag from the first non-positive one on (initial positive sequence)."""
    out = rho.copy()
    bad = np.nonzero(out[1:] <= 0.0)[0]
    if bad.size:
        out[1 + bad[0]:] = 0.0
    return out


def variance_inflation(rho: np.ndarray, n: np.ndarray | float) -> np.ndarray:
    """``VIF(n) = 1 + 2 sum_{k<n} (1 - k/n) rho_k`` for autocorrelation ``rho`` (L+1,), any shape of ``n``."""
    rho = np.asarray(rho, dtype=np.float64)
    n = np.asarray(n, dtype=np.float64)
    k = np.arange(1, len(rho))
    nn = np.maximum(n, 1.0)[..., None]
    terms = np.where(k < nn, (1.0 - k / nn) * rho[1:], 0.0)
    return np.maximum(1.0 + 2.0 * terms.sum(axis=-1), 1.0)


def ar1_autocorrelation(lag1: float, max_lag: int) -> np.ndarray:
    """``rho_k = lag1^k`` for ``k = 0..max_lag`` (max_lag+1,): the AR(1) process
    ``d_t = lag1 d_{t-1} + sqrt(1 - lag1^2) e_t``."""
    if not -1.0 < float(lag1) < 1.0:
        raise ValueError(f'lag1 must be in (-1, 1), got {lag1}')
    return float(lag1) ** np.arange(int(max_lag) + 1, dtype=np.float64)


@dataclass(frozen=True)
class CorrelationEstimate:
    """What :func:`shrunk_autocorrelation` found, over lags ``0..L``.

    ``rho`` (L+1,): the autocorrelation to use (posterior mean, zero from its first
    non-positive lag on, ``rho[0] = 1``); ``prior`` (L+1,); ``data_weight`` (L+1,): the
    share of the data in each lag's posterior, ``1 - posterior variance / prior variance``
    (0: the prior alone, 1: the data alone); ``pairs`` (L+1,): the lagged products pooled."""

    rho: np.ndarray
    prior: np.ndarray
    data_weight: np.ndarray
    pairs: np.ndarray


def shrunk_autocorrelation(residuals: np.ndarray, lengths: np.ndarray, *, prior: np.ndarray,
                           prior_sd: float, shape_sd: float = 0.05,
                           mean_removed: float | np.ndarray = 1.0) -> CorrelationEstimate:
    """Autocorrelation of unit-variance residuals pooled over sequences, shrunk towards ``prior``.

    Each sequence is a window of the K most recent frames of a track of ``n = lengths[s]``
    frames (the last ``min(n, K)`` slots, oldest first; earlier slots NaN) of a stationary
    unit-variance sequence ``d`` with autocorrelation ``rho``, less its fitted mean over all
    n frames. A 3-D point fitted to V views removes the projection ``P`` (rank 3) of the 2V
    whitened pixel means ``dbar``, ``e_t = d_t - P dbar``; pooled over the 2V components that
    is the share ``q = mean_removed = trace(P S) / 2V`` of a full mean removal (q = 1: the
    mean itself), ``S`` the correlation of the 2V components (``trace(P) / 2V = 3 / (2V)``
    for independent views; views correlated along the fit's column space lose more). With
    ``a = 1/n`` the mean's weights, ``(R a)_t = (1/n) sum_u rho_|t-u|`` and
    ``a^T R a = VIF(n) / n``, per component on average

        E[e_t e_{t+k}] = rho_k - q ((R a)_t + (R a)_{t+k} - a^T R a),

    linear in ``rho``. So the pooled lagged means ``c_k = sum e_t e_{t+k} / pairs_k``
    (k = 1..L; ``c_0`` is left out: it measures ``Sigma_x`` too) are ``c = alpha + B rho +
    noise``, ``alpha, B`` summed exactly over the sequences' lengths, the noise variance
    ``F_k / pairs_k`` (Bartlett: ``F_k = sum_j rho_j^2 + rho_{j+k} rho_{j-k}`` at the prior).
    The prior is Gaussian about ``prior`` with covariance

        C = prior_sd^2 g g^T + shape_sd^2 I,      g_k = k prior_1^(k-1),

    an uncertain AR(1) lag-1 (``g = d(lag1^k)/d lag1``) plus independent departures of each
    lag from the AR(1) shape. The estimate is the posterior mean (ridge regression towards
    the prior),

        rho = (B^T V^-1 B + C^-1)^-1 (B^T V^-1 (c - alpha) + C^-1 prior).

    While the windows are few or short it stays near the prior: a window of 3 frames barely
    tells ``rho`` from its mean's removal, and the overall level of ``rho`` is what short
    windows tell least (a shift of every lag is mostly absorbed by the mean). With many
    pairs it is the data's de-biased estimate. Lags beyond L are taken as 0 in ``(R a)_t``;
    lags from the first non-positive posterior mean on are set to 0 (initial positive
    sequence), so noise at large lags cannot add up in ``VIF``.

    Args:
        residuals: (S, K, 2) whitened residuals, both axes of a sequence sharing its
            length (NaN: missing); K - 1 is the largest lag L estimated.
        lengths: (S,) frames each sequence's mean was taken over (>= its window).
        prior: (K,) prior autocorrelation ``rho_0..rho_L`` (e.g. :func:`ar1_autocorrelation`).
        prior_sd: prior standard deviation of the AR(1) lag-1, > 0.
        shape_sd: prior standard deviation of each lag's departure from the AR(1), > 0.
        mean_removed: the share ``q`` of the mean removed, in [0, 1]: one for all, or (S,) one
            per sequence.
    """
    r = np.asarray(residuals, dtype=np.float64)
    if r.ndim != 3 or r.shape[-1] != 2:
        raise ValueError(f'residuals must have shape (S, K, 2), got {r.shape}')
    n_seq, k_len = r.shape[:2]
    pri = np.asarray(prior, dtype=np.float64)
    if pri.shape != (k_len,):
        raise ValueError(f'prior must have shape ({k_len},) (lags 0..K-1), got {pri.shape}')
    if not (prior_sd > 0 and shape_sd > 0):
        raise ValueError(f'prior_sd and shape_sd must be > 0, got {prior_sd}, {shape_sd}')
    q = np.broadcast_to(np.asarray(mean_removed, dtype=np.float64), (n_seq,))
    if not ((q >= 0.0) & (q <= 1.0)).all():
        raise ValueError(f'mean_removed must be in [0, 1], got {mean_removed}')
    n = np.asarray(lengths, dtype=np.int64).reshape(n_seq)
    lags = k_len - 1
    ok = np.isfinite(r).all(axis=-1)
    use = ok.sum(axis=1) >= 2
    sums, pairs = _lagged_sums(np.where(ok[..., None], r, 0.0)[use], ok[use], lags)
    prior_used = pri.copy()
    prior_used[0] = 1.0
    if lags < 1 or not (pairs[1:] > 0).any():
        return CorrelationEstimate(_truncate(prior_used), pri, np.zeros(k_len), pairs)
    # expected sums per distinct length: its sequences' pairs (two axes each) less their shares q
    # of the mean-removal terms
    lens, which, counts = np.unique(np.maximum(n[use], 2), return_inverse=True, return_counts=True)
    q_sums = np.bincount(which, weights=q[use], minlength=len(lens))
    removal, per_length_pairs = _expected_removal(lens, k_len)
    exp_pairs = (2.0 * counts) @ per_length_pairs
    coef = np.diag(exp_pairs) - np.einsum('d,dkj->kj', 2.0 * q_sums, removal)
    rows = np.flatnonzero((pairs > 0) & (exp_pairs > 0))
    rows = rows[rows >= 1]
    c_hat = sums[rows] / pairs[rows]
    model = coef[rows] / exp_pairs[rows, None]  # per-pair expectation: model[:, 0] + model[:, 1:] @ rho_1..L
    sym = np.concatenate([prior_used[:0:-1], prior_used])  # rho_{-L..L} at the prior, for Bartlett's F_k
    fk = np.array([_bartlett(sym, int(k)) for k in rows])
    w = pairs[rows] / fk  # 1 / noise variance of each c_k
    b = model[:, 1:]
    kk = np.arange(1, lags + 1)
    slope = kk * prior_used[1] ** (kk - 1)  # d(lag1^k)/d(lag1)
    prior_cov = float(prior_sd) ** 2 * np.outer(slope, slope) + float(shape_sd) ** 2 * np.eye(lags)
    prior_prec = np.linalg.inv(prior_cov)
    a_mat = b.T @ (w[:, None] * b) + prior_prec
    rhs = b.T @ (w * (c_hat - model[:, 0])) + prior_prec @ prior_used[1:]
    post_cov = np.linalg.inv(a_mat)
    mean = post_cov @ rhs
    rho = np.concatenate([[1.0], np.clip(mean, -1.0, 0.999)])
    weight = np.concatenate([[0.0], np.clip(1.0 - np.diag(post_cov) / np.diag(prior_cov), 0.0, 1.0)])
    return CorrelationEstimate(_truncate(rho), pri, weight, pairs)


def _bartlett(sym: np.ndarray, k: int) -> float:
    """Bartlett's ``F_k = sum_j rho_j^2 + rho_{j+k} rho_{j-k}`` from ``rho_{-L..L}`` (2L+1,), zero beyond."""
    padded = np.concatenate([np.zeros(k), sym, np.zeros(k)])
    shifted = padded[2 * k:] * padded[:len(padded) - 2 * k]
    return float(np.sum(sym ** 2) + np.sum(shifted))


def _lagged_sums(r: np.ndarray, ok: np.ndarray, lags: int) -> tuple[np.ndarray, np.ndarray]:
    """``sum e_t e_{t+k}`` over sequences and axes of ``r`` (S, K, 2) (zero where not ``ok``), and the
    pair counts (both (lags+1,)), by FFT (Wiener-Khinchin), zero-padded against wrap-around."""
    k_len = r.shape[1]
    if len(r) == 0:
        return np.zeros(lags + 1), np.zeros(lags + 1)
    size = 1 << int(np.ceil(np.log2(2 * max(k_len, 1))))
    seq = r.transpose(0, 2, 1).reshape(-1, k_len)
    valid = np.repeat(ok, 2, axis=0).astype(np.float64)
    spec = np.fft.rfft(np.stack([seq, valid]), n=size, axis=-1)
    lagged = np.fft.irfft(spec * spec.conj(), n=size, axis=-1)[..., :lags + 1].sum(axis=1)
    return lagged[0], np.rint(lagged[1])


def _expected_removal(lengths: np.ndarray, k_len: int) -> tuple[np.ndarray, np.ndarray]:
    """For sequences of tracks of ``lengths`` (D,) frames whose windows are their last ``w = min(n, K)``
    frames: ``removal`` (D, K, K) and the pair counts ``p`` (D, K), such that with the share q of each
    mean removed ``E[sum_t e_t e_{t+k}] = p[d, k] rho_k - q removal[d, k] @ rho`` over ``rho_0..rho_{K-1}``
    (``removal``: the sum over the lag-k pairs of ``(R a)_t + (R a)_{t+k} - a^T R a``)."""
    n = np.asarray(lengths, dtype=np.int64)[:, None, None]  # (D, 1, 1)
    w = np.minimum(n, k_len)
    i = np.arange(k_len)[None, :, None]
    t = n - w + 1 + i  # track frames (1-based) of the window's rows; rows i >= w are not in it
    j = np.arange(k_len)[None, None, :]
    count = (t - j >= 1).astype(np.float64) + (t + j <= n)  # frames u of the track with |t - u| = j
    count[:, :, 0] = 1.0
    g = np.where(i < w, count / n, 0.0)  # (R a)_t = g[d, i] @ rho, (D, K, K)
    h = np.where(j[:, 0] < n[:, 0], 2.0 * (n[:, 0] - j[:, 0]) / n[:, 0] ** 2, 0.0)  # a^T R a = h[d] @ rho
    h[:, 0] = 1.0 / n[:, 0, 0]
    csum = np.concatenate([np.zeros((len(n), 1, k_len)), np.cumsum(g, axis=1)], axis=1)  # sums of rows < i
    k = np.arange(k_len)
    w1 = w[:, 0, 0]
    p = np.clip(w1[:, None] - k[None], 0, None)  # (D, K) pairs per lag
    rows = np.arange(len(n))[:, None]
    first = csum[rows, p]                                                  # sum over pairs of (R a)_t
    second = csum[rows, w1[:, None]] - csum[rows, np.minimum(k[None], w1[:, None])]  # ... of (R a)_{t+k}
    return first + second - p[:, :, None] * h[:, None, :], p.astype(np.float64)
