"""Tests for the spectral / lab wavy water surface (``wavy_triangulation.sim.wave_surface``)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from wavy_triangulation.sim.wave_surface import WaveParameters, WaveSurface, dispersion, phase_speed
from wavy_triangulation.errors import InputError

SMALL = dict(domain=2.0, grid=128)


@pytest.fixture(scope='module')
def sea() -> WaveSurface:
    return WaveSurface.from_parameters(WaveParameters(seed=3))


def test_real_hermitian_and_peak_to_peak(sea: WaveSurface) -> None:
    for t in (0.0, 0.37):
        spec = sea.spectrum(t)
        neg = np.roll(spec[::-1, ::-1], 1, axis=(0, 1))
        np.testing.assert_allclose(spec, np.conj(neg), atol=1e-15)
        field = np.fft.ifft2(spec * sea.grid ** 2)
        assert np.max(np.abs(field.imag)) < 1e-12 * np.max(np.abs(field.real))
        assert np.isrealobj(sea.height_grid(t))
    eta = sea.height_grid(0.0)
    assert eta.max() - eta.min() == pytest.approx(0.02, rel=1e-12)
    assert abs(eta.mean()) < 1e-12
    p2p = WaveSurface.from_parameters(WaveParameters(peak_to_peak=0.005, **SMALL)).statistics(0.0).peak_to_peak
    assert p2p == pytest.approx(0.005, rel=1e-12)


def test_deterministic_by_seed() -> None:
    a = WaveSurface.from_parameters(WaveParameters(seed=7, **SMALL)).height_grid(0.5)
    b = WaveSurface.from_parameters(WaveParameters(seed=7, **SMALL)).height_grid(0.5)
    c = WaveSurface.from_parameters(WaveParameters(seed=8, **SMALL)).height_grid(0.5)
    np.testing.assert_array_equal(a, b)
    assert np.corrcoef(a.ravel(), c.ravel())[0, 1] < 0.5


def test_periodic_point_queries(sea: WaveSurface) -> None:
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-3, 3, (2, 50))
    L = sea.domain
    for sx, sy in ((L, 0.0), (0.0, -L), (2 * L, L)):
        np.testing.assert_allclose(sea.height(x + sx, y + sy, 0.2), sea.height(x, y, 0.2), atol=1e-13)
        for u, v in zip(sea.slopes(x + sx, y + sy, 0.2), sea.slopes(x, y, 0.2)):
            np.testing.assert_allclose(u, v, atol=1e-12)


def test_spectral_slopes_match_finite_differences() -> None:
    s = WaveSurface.from_parameters(WaveParameters(wind_direction=0.7, **SMALL))
    eta, (ex, ey) = s.height_grid(0.1), s.slope_grid(0.1)
    d = s.spacing
    # 4th-order periodic central differences
    fd = [(-np.roll(eta, -2, ax) + 8 * np.roll(eta, -1, ax) - 8 * np.roll(eta, 1, ax) + np.roll(eta, 2, ax)) / (12 * d)
          for ax in (0, 1)]
    k = 2 * np.pi * np.fft.fftfreq(s.grid, d)
    low = (np.abs(k)[:, None] * d < 0.3) & (np.abs(k)[None, :] * d < 0.3)  # FD error (kd)^4/30 < 3e-4
    for spectral, diff in zip((ex, ey), fd):
        rel = np.sqrt(np.mean((spectral - diff) ** 2) / np.mean(spectral ** 2))
        assert rel < 0.3  # slopes have energy up to Nyquist, where 4th-order FD underestimates
        band = lambda f: np.fft.ifft2(np.fft.fft2(f) * low).real  # noqa: E731
        assert np.max(np.abs(band(spectral) - band(diff))) < 1e-3 * np.max(np.abs(band(spectral)))


def test_point_queries_at_nodes_and_between(sea: WaveSurface) -> None:
    x, y = sea.coordinates()
    X, Y = np.meshgrid(x[::9], y[::7], indexing='ij')
    t = 0.25
    eta, (ex, ey) = sea.height_grid(t), sea.slope_grid(t)
    np.testing.assert_allclose(sea.height(X, Y, t), eta[::9, ::7], atol=1e-14)
    hx, hy = sea.slopes(X, Y, t)
    np.testing.assert_array_equal(sea.height_and_slopes(X, Y, t)[1], hx)
    np.testing.assert_allclose(hx, ex[::9, ::7], atol=1e-12)
    np.testing.assert_allclose(hy, ey[::9, ::7], atol=1e-12)
    # shape handling and unit normals
    pts = np.random.default_rng(1).uniform(0, 4, (3, 5, 2))
    n = sea.normals(pts[..., 0], pts[..., 1], t)
    assert n.shape == (3, 5, 3) and sea.height(pts[..., 0], 0.3, t).shape == (3, 5)
    np.testing.assert_allclose(np.linalg.norm(n, axis=-1), 1.0)
    assert np.all(n[..., 2] > 0.9)
    # slopes are the derivative of the interpolated height (consistent pair), also off-node
    xs, ys, h = 1.2345, 0.5678, 1e-6
    fdx = (sea.height(xs + h, ys, t) - sea.height(xs - h, ys, t)) / (2 * h)
    fdy = (sea.height(xs, ys + h, t) - sea.height(xs, ys - h, t)) / (2 * h)
    np.testing.assert_allclose(sea.slopes(xs, ys, t), (fdx, fdy), atol=1e-7)
    # C1 across a cell boundary, and smooth: close to the spectral (band-limited) truth mid-cell
    xb, eps = x[40], 1e-9
    for q in (sea.height, lambda a, b, c: sea.slopes(a, b, c)[0]):
        assert abs(q(xb - eps, 0.31, t) - q(xb + eps, 0.31, t)) < 1e-7
    spec = sea.spectrum(t)
    xm, ym = (x[10] + x[11]) / 2, (y[20] + y[21]) / 2
    truth = np.real(np.sum(spec * np.exp(1j * (sea._kx * xm + sea._ky * ym))))
    assert abs(sea.height(xm, ym, t) - truth) < 1e-3 * 0.02


def test_statistics_order_of_magnitude(sea: WaveSurface) -> None:
    st = sea.statistics(0.0)
    assert st.peak_to_peak == pytest.approx(0.02)
    assert 0.001 < st.rms_height < 0.01
    assert st.rms_slope_upwind > st.rms_slope_crosswind  # cos^2s spreading around +x
    assert st.rms_slope_x == pytest.approx(st.rms_slope_upwind)
    # within a decade of Cox & Munk (~0.09 at 2.5 m/s); a 2 cm, 4 m-domain sea is gentler
    assert 0.1 * st.cox_munk_rms_slope_upwind < st.rms_slope_upwind < st.cox_munk_rms_slope_upwind


def test_capillary_dispersion_minimum_phase_speed() -> None:
    lam = np.linspace(0.005, 0.05, 4001)
    c = phase_speed(lam)
    assert lam[np.argmin(c)] == pytest.approx(0.0171, abs=2e-4)
    assert c.min() == pytest.approx((4 * 9.81 * 0.0728 / 1000) ** 0.25, rel=1e-6)
    assert c.min() == pytest.approx(0.231, abs=1e-3)
    assert phase_speed(0.017, surface_tension=0.0) == pytest.approx(math.sqrt(9.81 * 0.017 / (2 * math.pi)))
    assert dispersion(2 * math.pi) == pytest.approx(math.sqrt(9.81 * 2 * math.pi + 7.28e-5 * (2 * math.pi) ** 3))


def test_lab_ripple_is_analytic_sinusoid_with_capillary_phase_speed() -> None:
    a, lam, th, ph = 1e-3, 0.017, 0.4, 0.3
    s = WaveSurface.lab([(a, lam, th, ph)], domain=0.5, grid=64)
    k = 2 * math.pi / lam
    w = math.sqrt(9.81 * k + 0.0728 / 1000 * k ** 3)
    x, y = np.random.default_rng(2).uniform(-1, 1, (2, 200))
    for t in (0.0, 0.13):
        arg = k * (np.cos(th) * x + np.sin(th) * y) - w * t + ph
        np.testing.assert_allclose(s.height(x, y, t), a * np.cos(arg), atol=1e-15)
        hx, hy = s.slopes(x, y, t)
        np.testing.assert_allclose(hx, -a * k * np.cos(th) * np.sin(arg), atol=1e-14)
        np.testing.assert_allclose(hy, -a * k * np.sin(th) * np.sin(arg), atol=1e-14)
    X, Y = np.meshgrid(*s.coordinates(), indexing='ij')
    np.testing.assert_allclose(s.height_grid(0.2), s.height(X, Y, 0.2), atol=1e-15)
    # the crest pattern moves along the ripple direction at c = w / k ~ 0.231 m/s
    c, dt = 0.2312, 0.05
    shift = c * dt * np.array([np.cos(th), np.sin(th)])
    np.testing.assert_allclose(s.height(x + shift[0], y + shift[1], dt), s.height(x, y, 0.0), atol=2e-6)
    gravity_only = math.sqrt(9.81 / k) * dt * np.array([np.cos(th), np.sin(th)])
    assert np.max(np.abs(s.height(x + gravity_only[0], y + gravity_only[1], dt) - s.height(x, y, 0.0))) > 5e-4
    two = WaveSurface.lab([(a, lam, th, ph), (2e-3, 0.1, -1.0, 0.0)])
    assert two.height_grid(0.0).max() - two.height_grid(0.0).min() <= 2 * 3e-3 + 1e-12


@pytest.mark.parametrize('direction', [0.0, 2.0])
def test_waves_propagate_downwind(direction: float) -> None:
    s = WaveSurface.from_parameters(WaveParameters(wind_direction=direction, seed=11))
    dt = 0.08
    a, b = s.height_grid(1.0), s.height_grid(1.0 + dt)
    corr = np.real(np.fft.ifft2(np.conj(np.fft.fft2(a)) * np.fft.fft2(b)))  # b(x) ~ a(x - shift)
    i, j = np.unravel_index(np.argmax(corr), corr.shape)
    n = s.grid
    shift = np.array([(i + n // 2) % n - n // 2, (j + n // 2) % n - n // 2]) * s.spacing
    wind = np.array([np.cos(direction), np.sin(direction)])
    along, across = shift @ wind, shift @ np.array([-wind[1], wind[0]])
    # dominant components (k ~ 2-6 rad/m) travel at sqrt(g/k) ~ 1.3-2.2 m/s
    assert 0.6 * dt < along < 2.6 * dt
    assert abs(across) < 0.5 * along


def test_bad_parameters_name_themselves() -> None:
    cases = {'wind_speed': -1.0, 'peak_to_peak': 0.0, 'domain': float('nan'), 'grid': 255,
             'spreading': -2.0, 'surface_tension': -0.1, 'density': 0.0, 'gravity': 0.0,
             'seed': -1, 'wind_direction': float('inf'), 'capillary': 'yes'}
    for name, value in cases.items():
        with pytest.raises(InputError, match=name):
            WaveParameters(**{name: value})
    with pytest.raises(InputError, match='grid'):
        WaveParameters(grid=64.0)
    with pytest.raises(InputError, match=r'ripples\[0\]\.wavelength'):
        WaveSurface.lab([(1e-3, 0.0, 0.0, 0.0)])
    with pytest.raises(InputError, match=r'ripples\[1\]'):
        WaveSurface.lab([(1e-3, 0.02, 0.0, 0.0), (1e-3, 0.02)])
    with pytest.raises(InputError, match='ripples'):
        WaveSurface.lab([])
    with pytest.raises(InputError, match='t must'):
        WaveSurface.lab([(1e-3, 0.02, 0.0, 0.0)]).height(0.0, 0.0, float('nan'))
