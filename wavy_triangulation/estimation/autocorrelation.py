"""Temporal correlation of the distortion and the effective number of frames.

Alterman §5: distortions are correlated in time (lag-1 ~ 0.6, correlation time
~ 9 frames at 30 fps), while eq. (19)/(22) multiply per-frame likelihoods as if
independent, which shrinks the uncertainty set too fast. The variance of a mean
of ``n`` stationary samples with autocorrelation ``rho_k`` is ``sigma^2 / n``
times the variance inflation factor (Priestley 1981, eq. 5.3.5)

    VIF(n) = 1 + 2 sum_{k=1}^{n-1} (1 - k/n) rho_k,     n_eff = n / VIF(n),

so widening the Fisher information of a track by ``1 / VIF`` restores the
nominal coverage of its box. ``rho_k`` is estimated from the tracks' own
residuals, pooled over tracks, truncated at the first non-positive lag
(Geyer's initial positive sequence), and corrected for the bias of removing each
track's fitted mean (``E[rho_hat_k] ~ rho_k - VIF(n)/n``), which is large for
short tracks and solved self-consistently.
"""
from __future__ import annotations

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
