"""Vector Snell refraction, vectorised over rays.

Alterman et al. 2017 eq. (3)-(5) and Agrawal et al. 2012 eq. (2)-(3):

    v_out = eta * v_in + (cos(theta_out) - eta * cos(theta_in)) * N,
    eta = mu_in / mu_out,  cos(theta_in) = v_in . N,
    cos(theta_out) = sqrt(1 - eta^2 (1 - cos^2(theta_in))),

with the unit normal ``N`` oriented along the propagation (``v_in . N > 0``).
Total internal reflection (the square root of a negative number) is flagged:
the output is NaN and the returned mask is False. Nothing here ever returns a
wrong number silently.
"""
from __future__ import annotations

import numpy as np


def refract(
    directions: np.ndarray,
    normal: np.ndarray,
    mu_in: float,
    mu_out: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Refract unit ``directions`` (..., 3) at a plane with unit ``normal`` (3,) or (..., 3).

    The normal may point either way; it is flipped per ray to point along the
    propagation. Returns ``(refracted (..., 3), valid (...))``; invalid rays
    (total internal reflection, or grazing the plane) are NaN.
    """
    d = np.asarray(directions, dtype=np.float64)
    n = np.asarray(normal, dtype=np.float64)
    cos_in = np.sum(d * n, axis=-1)
    sign = np.where(cos_in < 0.0, -1.0, 1.0)
    cos_in = cos_in * sign
    eta = mu_in / mu_out
    cos_out_sq = 1.0 - eta * eta * (1.0 - cos_in * cos_in)
    valid = (cos_out_sq > 0.0) & (cos_in > 0.0)
    cos_out = np.sqrt(np.where(valid, cos_out_sq, np.nan))
    out = eta * d + ((cos_out - eta * cos_in) * sign)[..., None] * n
    return out, valid


def refract_with_tangents(
    directions: np.ndarray,
    tangents: np.ndarray,
    normal: np.ndarray,
    mu_in: float,
    mu_out: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`refract` plus forward-mode derivatives.

    ``tangents`` (..., 3, K) are d(directions)/d(theta) for K parameters; the
    returned tangents are d(refracted)/d(theta), exact (not finite differences).
    The normal is fixed (does not depend on theta). Directions must be unit.
    """
    d = np.asarray(directions, dtype=np.float64)
    dd = np.asarray(tangents, dtype=np.float64)
    n = np.asarray(normal, dtype=np.float64)
    out, valid = refract(d, n, mu_in, mu_out)
    cos_in = np.sum(d * n, axis=-1)
    sign = np.where(cos_in < 0.0, -1.0, 1.0)
    eta = mu_in / mu_out
    cos_abs = cos_in * sign
    cos_out = np.sqrt(np.where(valid, 1.0 - eta * eta * (1.0 - cos_abs * cos_abs), np.nan))
    # d cos_in = n . dd ;  d cos_out = eta^2 cos_in d cos_in / cos_out
    dcos = _dot_tangent(n, dd) * sign[..., None]
    dcos_out = (eta * eta * cos_abs / cos_out)[..., None] * dcos
    coeff = (dcos_out - eta * dcos) * sign[..., None]
    n_b = np.broadcast_to(n, d.shape)
    dout = eta * dd + n_b[..., :, None] * coeff[..., None, :]
    return out, dout, valid


def _dot_tangent(n: np.ndarray, dd: np.ndarray) -> np.ndarray:
    """``n . dd`` for a normal (3,) or (..., 3) and tangents (..., 3, K) -> (..., K)."""
    n = np.asarray(n)
    if n.ndim == 1:
        return n[0] * dd[..., 0, :] + n[1] * dd[..., 1, :] + n[2] * dd[..., 2, :]
    return np.sum(n[..., :, None] * dd, axis=-2)
