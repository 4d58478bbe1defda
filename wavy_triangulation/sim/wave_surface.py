"""Random, time-evolving wavy water surface ``z = h0 + eta(x, y, t)`` (numpy only).

Linear (Tessendorf-style) spectral synthesis on a periodic ``grid x grid`` square of
side ``domain`` (metres), grid axis 0 = x, axis 1 = y, node (i, j) at (i dx, j dx),
``dx = domain / grid``. ``eta`` is the elevation about the mean level (mean 0); the
mean level itself belongs to the caller (``ray_tracer.HeightField`` protocol).

    eta(x, t) = sum_k H(k, t) exp(i k.x),
    H(k, t)   = h0(k) exp(i w t) + conj(h0(-k)) exp(-i w t)         (Hermitian -> real)
    h0(k)     = (xi_r + i xi_i) / sqrt(2) * sqrt(P(-k)),  xi ~ N(0, 1)
    w(k)^2    = g k + (gamma / rho) k^3                               (gravity-capillary)

With this sign convention ``h0(k) e^{iwt} e^{ik.x}`` travels along -k and
``conj(h0(-k)) e^{-iwt} e^{ik.x}`` along +k, so ``h0(k)`` uses ``P(-k)``: the wave
travelling along +k has spectral density P(k). The spectrum (2-D, per unit k-area) is

    P(k) = A [exp(-1/(k L)^2) + c_cap exp(-ln^2(k/k_m) / (2 s_cap^2))] k^-4 D(theta),
    L = U^2 / g,  k_m = sqrt(rho g / gamma) (= 367 rad/m, lambda_m = 1.71 cm),
    D(theta) = cos^{2s}((theta - theta_wind) / 2)            (Longuet-Higgins, one-sided)

i.e. a Phillips (k^-4, saturated curvature) gravity range plus, when ``capillary``, a
log-normal bump of gain ``c_cap = capillary_gain`` (``c_cap = 1`` doubles the curvature
spectrum k^4 P at k_m; log-width ``s_cap = 0.5``) for the gravity-capillary ripples.
The spectrum is represented up to the grid Nyquist ``pi grid / domain`` (402 rad/m,
wavelength 1.56 cm, for the defaults), which is what ends the ripple band: a k^-4
slope spectrum holds equal slope variance per octave, so the shortest resolved ripples
set how fast the distortion decorrelates between frames. The defaults (4 m, 512, gain
0.1, s = 3) give the pool rig of Alterman et al. 2017 §5 a lag-1 autocorrelation of
about 0.55 and a cross-view correlation of about 0.05 (x) / 0.18 (y) (paper: 0.6;
0.12 / 0.16); ``bench/wave_statistics.py`` measures them. The DC and Nyquist
rows/columns are zeroed (so spectral derivatives stay Hermitian). ``A`` is set so that
``max - min`` of the t = 0 height grid equals ``peak_to_peak`` exactly.

Point queries use bicubic **Hermite** interpolation of the spectral grids (eta,
eta_x, eta_y, eta_xy, all via FFT) with periodic wrap: the interpolant is C1, matches
grid heights *and* spectral slopes at nodes, and the returned slopes are exactly the
derivative of the returned height (consistent pair for Newton ray-surface
intersection). Lab mode (``WaveSurface.lab``) evaluates its sinusoids analytically.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Integral, Real
from typing import Sequence

import numpy as np

from ..errors import InputError

CAPILLARY_LOG_WIDTH = 0.5
_CACHE_SIZE = 8


def dispersion(k: np.ndarray, gravity: float = 9.81, surface_tension: float = 0.0728,
               density: float = 1000.0) -> np.ndarray:
    """Angular frequency ``w = sqrt(g k + (gamma/rho) k^3)`` (rad/s) for wavenumbers ``k`` (rad/m), any shape."""
    k = np.abs(np.asarray(k, dtype=np.float64))
    return np.sqrt(gravity * k + (surface_tension / density) * k ** 3)


def phase_speed(wavelength: np.ndarray, gravity: float = 9.81, surface_tension: float = 0.0728,
                density: float = 1000.0) -> np.ndarray:
    """Phase speed ``c = w / k`` (m/s) of waves of ``wavelength`` (m).

    Its minimum is (4 g gamma / rho)^(1/4) = 0.231 m/s at 1.71 cm."""
    k = 2.0 * np.pi / np.asarray(wavelength, dtype=np.float64)
    return dispersion(k, gravity, surface_tension, density) / k


def _positive(name: str, value: object, allow_zero: bool = False) -> float:
    ok = isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        bound = 'non-negative' if allow_zero else 'positive'
        raise InputError(f'{name} must be a {bound} finite number, got {value!r}')
    return float(value)


def _finite(name: str, value: object) -> float:
    if not (isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)):
        raise InputError(f'{name} must be a finite number, got {value!r}')
    return float(value)


def _grid_size(value: object) -> int:
    if not isinstance(value, Integral) or isinstance(value, bool) or value < 8 or value % 2:
        raise InputError(f'grid must be an even integer >= 8, got {value!r}')
    return int(value)


@dataclass(frozen=True)
class WaveParameters:
    """Wind-sea parameters (SI units; angles in rad, measured from +x towards +y)."""

    wind_speed: float = 2.5          # U (m/s); Phillips length L = U^2 / g
    peak_to_peak: float = 0.02       # max - min of eta over the grid at t = 0 (m)
    domain: float = 4.0              # side of the periodic square (m)
    grid: int = 512                  # FFT size per axis
    capillary: bool = True           # capillary band in P(k) and gamma k^3 in w(k)
    capillary_gain: float = 0.1      # c_cap, height of the ripple bump in k^4 P relative to the gravity range
    spreading: float = 3.0           # s in D = cos^{2s}(dtheta / 2)
    wind_direction: float = 0.0      # direction the waves travel towards (rad)
    seed: int = 0
    gravity: float = 9.81            # m/s^2
    surface_tension: float = 0.0728  # N/m (water-air, 20 C)
    density: float = 1000.0          # kg/m^3

    def __post_init__(self) -> None:
        for name in ('wind_speed', 'peak_to_peak', 'domain', 'gravity', 'density'):
            _positive(name, getattr(self, name))
        _positive('surface_tension', self.surface_tension, allow_zero=True)
        _positive('spreading', self.spreading, allow_zero=True)
        _positive('capillary_gain', self.capillary_gain, allow_zero=True)
        _finite('wind_direction', self.wind_direction)
        _grid_size(self.grid)
        if not isinstance(self.capillary, (bool, np.bool_)):
            raise InputError(f'capillary must be a bool, got {self.capillary!r}')
        if not isinstance(self.seed, Integral) or isinstance(self.seed, bool) or self.seed < 0:
            raise InputError(f'seed must be a non-negative integer, got {self.seed!r}')


@dataclass(frozen=True)
class SurfaceStatistics:
    """Grid statistics of eta at one time; slopes are dimensionless (rms of d eta/dx...).

    ``cox_munk_*`` are the clean-surface Cox & Munk (1954) rms slopes for the wind speed,
    sigma_u^2 = 3.16e-3 U, sigma_c^2 = 0.003 + 1.92e-3 U (None in lab mode)."""

    rms_height: float
    peak_to_peak: float
    rms_slope_x: float
    rms_slope_y: float
    rms_slope_upwind: float
    rms_slope_crosswind: float
    cox_munk_rms_slope_upwind: float | None
    cox_munk_rms_slope_crosswind: float | None


class WaveSurface:
    """Periodic water-surface elevation; build with ``from_parameters`` or ``lab``."""

    def __init__(self, domain: float, grid: int, omega_scale: tuple[float, float, float],
                 h0: np.ndarray | None = None, ripples: np.ndarray | None = None,
                 parameters: WaveParameters | None = None) -> None:
        self.domain = _positive('domain', domain)
        self.grid = _grid_size(grid)
        self.spacing = self.domain / self.grid
        self.parameters = parameters
        self._g, self._gamma, self._rho = omega_scale
        k1 = 2.0 * np.pi * np.fft.fftfreq(self.grid, d=self.spacing)
        self._kx, self._ky = k1[:, None], k1[None, :]
        self._omega = dispersion(np.hypot(self._kx, self._ky), self._g, self._gamma, self._rho)
        self._h0, self._ripples = h0, ripples
        if h0 is not None:  # h0 at index -k, as (-i) mod N
            self._h0_neg = np.roll(h0[::-1, ::-1], 1, axis=(0, 1))
        self._cache: dict[float, tuple[np.ndarray, ...]] = {}

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_parameters(cls, p: WaveParameters = WaveParameters()) -> 'WaveSurface':
        """Random wind sea (see module docstring), normalised to ``p.peak_to_peak`` at t = 0."""
        if not isinstance(p, WaveParameters):
            raise TypeError(f'parameters must be a WaveParameters, got {type(p).__name__}')
        gamma = p.surface_tension if p.capillary else 0.0
        k1 = -2.0 * np.pi * np.fft.fftfreq(p.grid, d=p.domain / p.grid)
        kx, ky = k1[:, None], k1[None, :]  # -k: h0(k) carries P(-k)
        k = np.hypot(kx, ky)
        safe = np.where(k > 0, k, 1.0)
        length = p.wind_speed ** 2 / p.gravity
        band = np.exp(-1.0 / (safe * length) ** 2)
        if p.capillary and p.surface_tension > 0:
            k_m = math.sqrt(p.density * p.gravity / p.surface_tension)
            band = band + p.capillary_gain * np.exp(-np.log(safe / k_m) ** 2 / (2 * CAPILLARY_LOG_WIDTH ** 2))
        dtheta = np.arctan2(ky, kx) - p.wind_direction
        spectrum = band * safe ** -4.0 * np.abs(np.cos(0.5 * dtheta)) ** (2.0 * p.spreading)
        nyq = p.grid // 2
        spectrum[0, 0] = 0.0
        spectrum[nyq, :] = 0.0
        spectrum[:, nyq] = 0.0
        xi = np.random.default_rng(p.seed).standard_normal((2, p.grid, p.grid))
        h0 = (xi[0] + 1j * xi[1]) / math.sqrt(2.0) * np.sqrt(spectrum)
        surf = cls(p.domain, p.grid, (p.gravity, gamma, p.density), h0=h0, parameters=p)
        eta = surf.height_grid(0.0)
        span = float(eta.max() - eta.min())
        if not span > 0:
            raise InputError('parameters give an empty spectrum (check wind_speed, domain, grid)')
        return cls(p.domain, p.grid, (p.gravity, gamma, p.density), h0=h0 * (p.peak_to_peak / span), parameters=p)

    @classmethod
    def lab(cls, ripples: Sequence[tuple[float, float, float, float]], domain: float = 1.0, grid: int = 256,
            gravity: float = 9.81, surface_tension: float = 0.0728, density: float = 1000.0) -> 'WaveSurface':
        """Hand-made ripple trains ``eta = sum_n a_n cos(k_n . x - w(k_n) t + phi_n)``.

        ``ripples``: (amplitude a (m, half the train's peak-to-peak), wavelength (m),
        direction of travel (rad), phase phi (rad)); ``k_n = 2 pi / wavelength (cos, sin)``.
        Evaluated analytically (exact slopes); periodic on ``domain`` only if every
        ``k_n`` lies on the 2 pi / domain lattice. ``grid`` only sets ``height_grid``."""
        rows = []
        for n, r in enumerate(ripples):
            if len(r) != 4:
                raise InputError(f'ripples[{n}] must be (amplitude, wavelength, direction, phase), got {r!r}')
            rows.append((_positive(f'ripples[{n}].amplitude', r[0], allow_zero=True),
                         _positive(f'ripples[{n}].wavelength', r[1]),
                         _finite(f'ripples[{n}].direction', r[2]), _finite(f'ripples[{n}].phase', r[3])))
        if not rows:
            raise InputError('ripples must contain at least one (amplitude, wavelength, direction, phase)')
        scale = (_positive('gravity', gravity), _positive('surface_tension', surface_tension, allow_zero=True),
                 _positive('density', density))
        return cls(domain, grid, scale, ripples=np.array(rows, dtype=np.float64))

    # ------------------------------------------------------------------ grids
    def coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """Node coordinates x (grid,), y (grid,) = i dx in [0, domain); grids are indexed [ix, iy]."""
        c = np.arange(self.grid) * self.spacing
        return c, c.copy()

    def spectrum(self, t: float) -> np.ndarray:
        """Fourier coefficients H(k, t) (grid, grid), eta = sum H exp(i k.x); Hermitian."""
        t = _finite('t', t)
        if self._h0 is None:
            return np.fft.fft2(self.height_grid(t)) / self.grid ** 2
        w = self._omega * t
        return self._h0 * np.exp(1j * w) + np.conj(self._h0_neg) * np.exp(-1j * w)

    def _grids(self, t: float) -> tuple[np.ndarray, ...]:
        """Cached (eta, eta_x, eta_y, eta_xy) grids, each (grid, grid)."""
        t = _finite('t', t)
        if t not in self._cache:
            if self._h0 is None:
                x, y = self.coordinates()
                grids = self._analytic(x[:, None], y[None, :], t, cross=True)
            else:
                spec = self.spectrum(t) * self.grid ** 2
                ops = (1.0, 1j * self._kx, 1j * self._ky, -self._kx * self._ky)
                grids = tuple(np.fft.ifft2(spec * op).real for op in ops)
            if len(self._cache) >= _CACHE_SIZE:
                self._cache.pop(next(iter(self._cache)))
            self._cache[t] = grids
        return self._cache[t]

    def height_grid(self, t: float) -> np.ndarray:
        """eta at the nodes (grid, grid), indexed [ix, iy] (metres). Do not modify in place (cached)."""
        return self._grids(t)[0]

    def slope_grid(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(d eta/dx, d eta/dy) at the nodes, each (grid, grid), spectral: ifft(i kx H), ifft(i ky H)."""
        g = self._grids(t)
        return g[1], g[2]

    # ------------------------------------------------------------------ point queries
    def _analytic(self, x: np.ndarray, y: np.ndarray, t: float, cross: bool = False) -> tuple[np.ndarray, ...]:
        a, lam, th, ph = (self._ripples[:, i].reshape((-1,) + (1,) * np.ndim(x + y)) for i in range(4))
        k = 2.0 * np.pi / lam
        kx, ky = k * np.cos(th), k * np.sin(th)
        arg = kx * x + ky * y - dispersion(k, self._g, self._gamma, self._rho) * t + ph
        c, s = a * np.cos(arg), a * np.sin(arg)
        out = (c.sum(0), (-kx * s).sum(0), (-ky * s).sum(0))
        return out + ((-kx * ky * c).sum(0),) if cross else out

    def _query(self, x: np.ndarray, y: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Bicubic Hermite (C1) interpolation: eta, eta_x, eta_y with shape broadcast(x, y)."""
        x, y = np.broadcast_arrays(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64))
        t = _finite('t', t)
        if self._h0 is None:
            return self._analytic(x, y, t)
        f, fx, fy, fxy = self._grids(t)
        d, n = self.spacing, self.grid

        def basis(s: np.ndarray) -> tuple[np.ndarray, ...]:
            c = np.floor(s)
            u = s - c
            i0 = c.astype(np.int64) % n
            u2, u3 = u * u, u * u * u
            p = (2 * u3 - 3 * u2 + 1, -2 * u3 + 3 * u2)        # value basis at corners 0, 1
            q = ((u3 - 2 * u2 + u) * d, (u3 - u2) * d)           # derivative basis (x dx)
            dp = ((6 * u2 - 6 * u) / d, (-6 * u2 + 6 * u) / d)   # d/dx of p
            dq = (3 * u2 - 4 * u + 1, 3 * u2 - 2 * u)            # d/dx of q
            return (i0, (i0 + 1) % n), p, q, dp, dq

        finite = np.isfinite(x) & np.isfinite(y)  # rays that missed the surface query NaN: answer NaN
        if not finite.all():
            x, y = np.where(finite, x, 0.0), np.where(finite, y, 0.0)
        (ix, px, qx, dpx, dqx), (iy, py, qy, dpy, dqy) = basis(x / d), basis(y / d)
        h, hx, hy = (np.zeros(x.shape) for _ in range(3))
        flat = [g.reshape(-1) for g in (f, fx, fy, fxy)]  # 1-D gathers are ~3x faster than 2-D ones
        for a in (0, 1):
            for b in (0, 1):
                idx = ix[a] * n + iy[b]
                F, Fx, Fy, Fxy = (g[idx] for g in flat)
                h += F * px[a] * py[b] + Fx * qx[a] * py[b] + Fy * px[a] * qy[b] + Fxy * qx[a] * qy[b]
                hx += F * dpx[a] * py[b] + Fx * dqx[a] * py[b] + Fy * dpx[a] * qy[b] + Fxy * dqx[a] * qy[b]
                hy += F * px[a] * dpy[b] + Fx * qx[a] * dpy[b] + Fy * px[a] * dqy[b] + Fxy * qx[a] * dqy[b]
        if not finite.all():
            h, hx, hy = (np.where(finite, a, np.nan) for a in (h, hx, hy))
        return h, hx, hy

    def height(self, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
        """eta(x, y, t) (metres) for x, y of any broadcastable shape; periodic."""
        return self._query(x, y, t)[0]

    def slopes(self, x: np.ndarray, y: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(d eta/dx, d eta/dy), exact derivatives of ``height``'s interpolant; shape broadcast(x, y)."""
        _, hx, hy = self._query(x, y, t)
        return hx, hy

    def height_and_slopes(self, x: np.ndarray, y: np.ndarray,
                          t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(eta, eta_x, eta_y) in one interpolation pass (half the cost of height + slopes)."""
        return self._query(x, y, t)

    def normals(self, x: np.ndarray, y: np.ndarray, t: float) -> np.ndarray:
        """Upward unit normals (..., 3) = (-eta_x, -eta_y, 1) / sqrt(1 + eta_x^2 + eta_y^2)."""
        hx, hy = self.slopes(x, y, t)
        n = np.stack([-hx, -hy, np.ones_like(hx)], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    # ------------------------------------------------------------------ statistics
    def statistics(self, t: float = 0.0) -> SurfaceStatistics:
        """rms / peak-to-peak height and rms slopes over the grid at time t (see SurfaceStatistics)."""
        eta, sx, sy = self._grids(t)[:3]
        p = self.parameters
        wd = p.wind_direction if p is not None else 0.0
        up, cross = sx * math.cos(wd) + sy * math.sin(wd), -sx * math.sin(wd) + sy * math.cos(wd)
        rms = lambda a: float(np.sqrt(np.mean(a ** 2)))  # noqa: E731
        cm_u = math.sqrt(3.16e-3 * p.wind_speed) if p is not None else None
        cm_c = math.sqrt(0.003 + 1.92e-3 * p.wind_speed) if p is not None else None
        return SurfaceStatistics(float(np.std(eta)), float(eta.max() - eta.min()), rms(sx), rms(sy),
                                 rms(up), rms(cross), cm_u, cm_c)
