"""The image-domain PDF of the random refractive distortion ``d = x - x_flat``.

Alterman et al. 2017 §3.1, eq. (13): ``d ~ N(0, Sigma_x)``; §7, eq. (40): the
long-tail mixture ``p(d) = alpha N(0, Sigma_x) + (1 - alpha) N(0, P)`` with
``P = diag((k sigma_x)^2, (k sigma_y)^2)`` (paper: alpha = 0.98, k = 7).

Costs are expressed on the scale of ``S`` (eq. 32): twice the negative log
likelihood relative to a perfect measurement, so for the Gaussian
``cost(r) = r^T Sigma_x^-1 r`` and the uncertainty set of eq. 33 is
``S(X) - S(A_hat) < 2 log(1/tau)`` for either model.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..geometry.checks import ValueEquality, finite_array


class DistortionKind(str, enum.Enum):
    GAUSSIAN = 'gaussian'
    MIXTURE = 'mixture'


@dataclass(frozen=True, eq=False)
class DistortionModel(ValueEquality):
    """Distortion PDF of one view (pixels).

    Attributes:
        covariance: (2, 2) ``Sigma_x`` in px^2, symmetric positive definite.
        kind: ``'gaussian'`` (eq. 13) or ``'mixture'`` (eq. 40).
        alpha: weight of the core Gaussian in the mixture, in (0, 1].
        tail_scale: the tail's standard deviations as multiples of the core's.
    """

    covariance: np.ndarray = field(default_factory=lambda: np.eye(2) * 25.0)
    kind: DistortionKind = DistortionKind.GAUSSIAN
    alpha: float = 0.98
    tail_scale: float = 7.0

    def __post_init__(self) -> None:
        try:
            cov = finite_array(self.covariance, name='DistortionModel.covariance', shape=(2, 2)).copy()
        except ValueError as exc:  # a setting (a parameter file's, learn-distortion's), not our own call
            raise ParameterError(str(exc)) from None
        if not np.allclose(cov, cov.T, rtol=1e-9, atol=1e-12) or np.linalg.eigvalsh(cov)[0] <= 0.0:
            raise ParameterError(f'DistortionModel.covariance must be symmetric positive definite, got {cov.tolist()}')
        cov = 0.5 * (cov + cov.T)
        cov.setflags(write=False)
        object.__setattr__(self, 'covariance', cov)
        try:
            object.__setattr__(self, 'kind', DistortionKind(self.kind))
        except ValueError:
            raise ParameterError(f"DistortionModel.kind must be 'gaussian' or 'mixture', got {self.kind!r}") from None
        if not 0.0 < float(self.alpha) <= 1.0:
            raise ParameterError(f'DistortionModel.alpha must be in (0, 1], got {self.alpha}')
        if not float(self.tail_scale) > 1.0:
            raise ParameterError(f'DistortionModel.tail_scale must be > 1, got {self.tail_scale}')
        prec = np.linalg.inv(cov)
        prec.setflags(write=False)
        object.__setattr__(self, '_precision', prec)
        tail = np.diag(np.diag(cov)) * float(self.tail_scale) ** 2
        object.__setattr__(self, '_tail_precision', np.linalg.inv(tail))
        # log of the tail-to-core density ratio at r = 0 (normalisations)
        object.__setattr__(self, '_log_norm_ratio', 0.5 * (np.log(np.linalg.det(cov)) - np.log(np.linalg.det(tail))))
        alpha = float(self.alpha)  # log prior odds of the tail (unused when alpha = 1)
        odds = np.log1p(-alpha) - np.log(alpha) + self._log_norm_ratio if alpha < 1.0 else -np.inf
        object.__setattr__(self, '_log_odds_tail', float(odds))

    @classmethod
    def isotropic(cls, sigma_px: float, **kwargs: object) -> 'DistortionModel':
        """``Sigma_x = sigma^2 I`` (eq. 34)."""
        return cls(covariance=np.eye(2) * float(sigma_px) ** 2, **kwargs)  # type: ignore[arg-type]

    @property
    def precision(self) -> np.ndarray:
        """``Sigma_x^-1`` (2, 2)."""
        return self._precision  # type: ignore[attr-defined]

    @property
    def sigma(self) -> np.ndarray:
        """Per-axis standard deviations (2,) in px."""
        return np.sqrt(np.diag(self.covariance))

    def mahalanobis2(self, residuals: np.ndarray) -> np.ndarray:
        """``r^T Sigma_x^-1 r`` for residuals (..., 2) -> (...)."""
        r = np.asarray(residuals, dtype=np.float64)
        p = self.precision
        return p[0, 0] * r[..., 0] ** 2 + 2.0 * p[0, 1] * r[..., 0] * r[..., 1] + p[1, 1] * r[..., 1] ** 2

    def cost(self, residuals: np.ndarray) -> np.ndarray:
        """Per-measurement cost on the scale of ``S`` (module docstring), (..., 2) -> (...)."""
        m2 = self.mahalanobis2(residuals)
        if self.kind is DistortionKind.GAUSSIAN or self.alpha >= 1.0:
            return m2
        r = np.asarray(residuals, dtype=np.float64)
        pt = self._tail_precision  # type: ignore[attr-defined]
        t2 = pt[0, 0] * r[..., 0] ** 2 + 2.0 * pt[0, 1] * r[..., 0] * r[..., 1] + pt[1, 1] * r[..., 1] ** 2
        # -2 log(alpha e^{-m2/2} + (1-alpha) (|S|/|P|)^{1/2} e^{-t2/2}) + 2 log(alpha + (1-alpha)(...)^{1/2})
        a = np.log(self.alpha) - 0.5 * m2
        b = np.log1p(-self.alpha) + self._log_norm_ratio - 0.5 * t2  # type: ignore[attr-defined]
        top = np.logaddexp(a, b)
        ref = np.logaddexp(np.log(self.alpha), np.log1p(-self.alpha) + self._log_norm_ratio)  # type: ignore
        return -2.0 * (top - ref)

    def irls_precision(self, residuals: np.ndarray) -> np.ndarray:
        """Effective precision (..., 2, 2) of each measurement for IRLS / EM.

        For the mixture it is ``g Sigma^-1 + (1 - g) P^-1`` with ``g`` the
        posterior probability that the measurement came from the core
        Gaussian; the Gaussian model returns ``Sigma^-1`` everywhere.
        """
        r = np.asarray(residuals, dtype=np.float64)
        if self.kind is DistortionKind.GAUSSIAN or self.alpha >= 1.0:
            return np.broadcast_to(self.precision, r.shape[:-1] + (2, 2))
        g = self.core_responsibility(r)
        return g[..., None, None] * self.precision + (1.0 - g)[..., None, None] * self._tail_precision  # type: ignore

    @property
    def tail_precision(self) -> np.ndarray:
        """``P^-1`` (2, 2) of the mixture's tail (eq. 40); ``Sigma_x^-1`` for the Gaussian."""
        if self.kind is DistortionKind.GAUSSIAN or self.alpha >= 1.0:
            return self.precision
        return self._tail_precision  # type: ignore[attr-defined]

    def responsibility_terms(self) -> tuple[np.ndarray, float] | None:
        """What :meth:`core_responsibility` needs: ``Sigma^-1 - P^-1`` (2, 2) and the tail's log odds at
        ``r = 0``; None where every residual is the core's (a Gaussian, or ``alpha`` 1)."""
        if self.kind is DistortionKind.GAUSSIAN or self.alpha >= 1.0:
            return None
        return self.precision - self._tail_precision, float(self._log_odds_tail)  # type: ignore[attr-defined]

    def core_responsibility(self, residuals: np.ndarray) -> np.ndarray:
        """Posterior probability (...) that each residual came from the core Gaussian.

        ``g = 1 / (1 + exp(b - a))`` with ``a = log alpha - m2/2`` and
        ``b = log(1 - alpha) + log(|Sigma|/|P|)/2 - t2/2`` (one exp: a logistic
        function of the two Mahalanobis distances)."""
        r = np.asarray(residuals, dtype=np.float64)
        if self.kind is DistortionKind.GAUSSIAN or self.alpha >= 1.0:
            return np.ones(r.shape[:-1])
        pc, pt = self.precision, self._tail_precision  # type: ignore[attr-defined]
        r0, r1 = r[..., 0], r[..., 1]
        r00, r01, r11 = r0 * r0, r0 * r1, r1 * r1
        # (b - a) = const + (m2 - t2) / 2, with m2 - t2 = r^T (Sigma^-1 - P^-1) r
        d = pc - pt
        half_gap = 0.5 * (d[0, 0] * r00 + 2.0 * d[0, 1] * r01 + d[1, 1] * r11)
        log_odds = np.minimum(half_gap + self._log_odds_tail, 700.0)  # type: ignore[attr-defined]
        return 1.0 / (1.0 + np.exp(log_odds))


def uncertainty_threshold(tau: float) -> float:
    """``log tau^-2``: the ``S`` increase that bounds the uncertainty set (eq. 33)."""
    if not 0.0 < tau < 1.0:
        raise ValueError(f'tau must be in (0, 1), got {tau}')
    return -2.0 * float(np.log(tau))
