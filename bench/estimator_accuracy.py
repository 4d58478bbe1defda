"""Accuracy of the continuous ML estimator vs the number of frames (Alterman 2017, Fig. 12 style).

For each N_frames in N_LIST, N_POINTS random airborne points of the pool rig
(2 cameras, 27.5 cm baseline, 15 cm deep, f = 800 px) are observed over N
frames with distortion sigma = 5 px per axis and estimated by
``continuous_ml.estimate_tracks`` (quadratic box, tau = 0.01). Reported per N:

* the 3-D RMSE of the estimate (m; and relative: error / distance of the point
  from the rig origin), independent Gaussian distortion;
* the Cramer-Rao bound for the same points, from the Jacobians of x_flat at the
  truth: ``F = N sum_views J^T Sigma_x^-1 J``, ``CRLB RMSE = sqrt(mean tr F^-1)``;
* the ``1/sqrt(N)`` reference curve, anchored at the N = 1 CRLB;
* box coverage (share of points whose tau = 0.01 box contains the truth) for
  (a) independent Gaussian, (b) AR(1) in time with rho = 0.6 with the
  correlation correction on and (c) off (same data as (b)).

Reference for the coverage: the nominal coverage of the box
``+- sqrt(2 ln(1/tau) (H^-1)_kk)`` under an exact Gaussian posterior
``N(0, H^-1)`` (Monte Carlo with the CRLB covariances of the points; the box is
larger than the ellipsoid, whose coverage is P(chi2_3 < 2 ln(1/tau))).

Writes bench/out/estimator_accuracy.png.

Run: python bench/estimator_accuracy.py
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

from wavy_triangulation.estimation.continuous_ml import ContinuousConfig, estimate_tracks  # noqa: E402
from wavy_triangulation.estimation.distortion_model import DistortionModel, uncertainty_threshold  # noqa: E402
from wavy_triangulation.estimation.synthetic_tracks import make_tracks, pool_rig, random_points  # noqa: E402

N_LIST = (1, 2, 4, 8, 16, 32)
N_POINTS = 2000          # per N (fresh points per N)
SIGMA_PX = 5.0
RHO = 0.6
TAU = 0.01
MC_SAMPLES = 200         # per point, for the nominal coverage
OUT = Path(__file__).resolve().parent / 'out'


def progress(msg: str) -> None:
    print(f'\r[estimator_accuracy] {msg:70s}', end='', file=sys.stderr, flush=True)


def fisher_per_frame(cams, models, points: np.ndarray) -> np.ndarray:
    """Fisher information of ONE stereo frame at the truth (T, 3, 3): sum_views J^T Sigma^-1 J."""
    info = np.zeros((len(points), 3, 3))
    for cam, model in zip(cams, models):
        jac = cam.project(points, jacobian=True).jacobian  # (T, 2, 3) d x_flat / dX, px/m
        info += np.einsum('tai,ab,tbj->tij', jac, model.precision, jac)
    return info


def jacobian_check(cams, points: np.ndarray, h: float = 1e-6) -> float:
    """Max relative error of the analytic Jacobian vs central differences (sanity check of the CRLB)."""
    worst = 0.0
    for cam in cams:
        jac = cam.project(points, jacobian=True).jacobian
        num = np.empty_like(jac)
        for k in range(3):
            d = np.zeros(3)
            d[k] = h
            num[:, :, k] = (cam.project(points + d).pixels - cam.project(points - d).pixels) / (2 * h)
        worst = max(worst, float(np.max(np.linalg.norm(jac - num, axis=(1, 2)) / np.linalg.norm(num, axis=(1, 2)))))
    return worst


def run(cams, models, tracks, config: ContinuousConfig) -> dict[str, np.ndarray]:
    est = estimate_tracks(cams, models, tracks.pixels, config)
    pts = np.array([e.point for e in est])
    usable = np.array([e.usable for e in est])
    inside = np.array([e.box_contains(p) for e, p in zip(est, tracks.points)])
    return {'points': pts, 'usable': usable, 'inside': inside}


def nominal_box_coverage(rng: np.random.Generator, cov: np.ndarray, thr: float) -> float:
    """P(d in box) for d ~ N(0, cov_t), box half-widths sqrt(thr cov_kk), averaged over the points."""
    chol = np.linalg.cholesky(cov)  # (T, 3, 3)
    z = rng.standard_normal((len(cov), MC_SAMPLES, 3))
    d = np.einsum('tij,tsj->tsi', chol, z)
    half = np.sqrt(thr * np.einsum('tii->ti', cov))[:, None]
    return float(np.mean(np.all(np.abs(d) <= half, axis=-1)))


def main() -> None:
    t_start = time.perf_counter()
    rng = np.random.default_rng(20170612)
    cams = pool_rig()
    models = [DistortionModel.isotropic(SIGMA_PX)] * len(cams)
    thr = uncertainty_threshold(TAU)
    cfg_on = ContinuousConfig(tau=TAU, box='quadratic', correct_correlation=True)
    cfg_off = ContinuousConfig(tau=TAU, box='quadratic', correct_correlation=False)

    rows = []
    nominal = []
    jac_err = 0.0
    for i, n in enumerate(N_LIST):
        progress(f'N = {n:2d} ({i + 1}/{len(N_LIST)})')
        pts = random_points(rng, cams, N_POINTS)
        if i == 0:
            jac_err = jacobian_check(cams, pts[:200])
        f1 = fisher_per_frame(cams, models, pts)
        crlb_cov = np.linalg.inv(n * f1)
        nominal.append(nominal_box_coverage(rng, crlb_cov, thr))
        dist = np.linalg.norm(pts, axis=-1)

        gauss = make_tracks(rng, cams, pts, n, models)
        g = run(cams, models, gauss, cfg_on)
        err2 = np.sum((g['points'] - pts) ** 2, axis=-1)
        ok = g['usable'] & np.isfinite(err2)
        mse = float(np.mean(err2[ok]))
        crlb_mse = float(np.mean(np.trace(crlb_cov, axis1=1, axis2=2)[ok]))
        # standard error of the ratio sqrt(mse / crlb_mse) (delta method on the mean of err2)
        ratio = np.sqrt(mse / crlb_mse)
        ratio_se = 0.5 * ratio * float(np.std(err2[ok]) / np.sqrt(ok.sum()) / mse)

        ar1 = make_tracks(rng, cams, pts, n, models, rho=RHO)
        on = run(cams, models, ar1, cfg_on)
        off = run(cams, models, ar1, cfg_off)
        ar1_err2 = np.sum((on['points'] - pts) ** 2, axis=-1)
        rows.append({
            'n': n,
            'rmse_m': np.sqrt(mse),
            'crlb_m': np.sqrt(crlb_mse),
            'rmse_rel': float(np.sqrt(np.mean(err2[ok] / dist[ok] ** 2))),
            'crlb_rel': float(np.sqrt(np.mean(np.trace(crlb_cov, axis1=1, axis2=2)[ok] / dist[ok] ** 2))),
            'ratio': ratio,
            'ratio_se': ratio_se,
            'usable': float(np.mean(g['usable'])),
            'cov_gauss': float(np.mean(g['inside'] & g['usable'])),
            'cov_ar1_on': float(np.mean(on['inside'] & on['usable'])),
            'cov_ar1_off': float(np.mean(off['inside'] & off['usable'])),
            'ar1_rmse_m': float(np.sqrt(np.nanmean(ar1_err2[on['usable']]))),
            'ar1_usable': float(np.mean(on['usable'] & off['usable'])),
        })
    progress('done')
    print(file=sys.stderr)

    chi2_3 = _chi2_3_cdf(thr)
    nominal_cov = float(np.mean(nominal))
    print(f'pool rig, sigma = {SIGMA_PX} px, {N_POINTS} fresh random points per N, tau = {TAU} '
          f'(threshold 2 ln(1/tau) = {thr:.3f}), quadratic box')
    print(f'analytic Jacobian vs central differences: max relative error {jac_err:.2e}')
    print(f'nominal coverage of the box under an exact Gaussian posterior: {nominal_cov:.4f} '
          f'(ellipsoid: {chi2_3:.4f})')
    print(f"{'N':>3s} {'RMSE mm':>9s} {'CRLB mm':>9s} {'RMSE/CRLB':>12s} {'rel RMSE':>9s} {'rel CRLB':>9s} "
          f"{'1/sqrtN mm':>10s} {'usable':>7s} {'cov G':>6s} {'cov AR1+':>8s} {'cov AR1-':>8s} {'AR1 RMSE':>9s}")
    anchor = rows[0]['crlb_m']
    for r in rows:
        print(f"{r['n']:3d} {r['rmse_m'] * 1e3:9.3f} {r['crlb_m'] * 1e3:9.3f} {r['ratio']:7.3f}+-{r['ratio_se']:.3f} "
              f"{r['rmse_rel']:9.5f} {r['crlb_rel']:9.5f} {anchor / np.sqrt(r['n']) * 1e3:10.3f} {r['usable']:7.4f} "
              f"{r['cov_gauss']:6.3f} {r['cov_ar1_on']:8.3f} {r['cov_ar1_off']:8.3f} {r['ar1_rmse_m'] * 1e3:9.3f}")

    ge4 = [r for r in rows if r['n'] >= 4]
    metrics: dict[str, float] = {
        'n_points_per_n': N_POINTS,
        'sigma_px': SIGMA_PX,
        'jacobian_max_rel_err': jac_err,
        'nominal_box_coverage_gaussian_posterior': nominal_cov,
        'nominal_ellipsoid_coverage_chi2_3': chi2_3,
        'rmse_over_crlb_max_n_ge_4': max(r['ratio'] for r in ge4),
        'coverage_ar1_rho0.6': min(r['cov_ar1_on'] for r in ge4),
        'coverage_ar1_rho0.6_pooled_n_ge_4': float(np.mean([r['cov_ar1_on'] for r in ge4])),
        'coverage_ar1_rho0.6_uncorrected_min_n_ge_4': min(r['cov_ar1_off'] for r in ge4),
        'coverage_ar1_rho0.6_uncorrected_pooled_n_ge_4': float(np.mean([r['cov_ar1_off'] for r in ge4])),
        'coverage_gaussian_min_n_ge_4': min(r['cov_gauss'] for r in ge4),
        'coverage_gaussian_pooled_n_ge_4': float(np.mean([r['cov_gauss'] for r in ge4])),
    }
    for r in rows:
        n = r['n']
        metrics[f'rmse_m_n{n}'] = r['rmse_m']
        metrics[f'crlb_m_n{n}'] = r['crlb_m']
        metrics[f'rmse_rel_n{n}'] = r['rmse_rel']
        metrics[f'rmse_over_crlb_n{n}'] = r['ratio']
        metrics[f'coverage_gaussian_n{n}'] = r['cov_gauss']
        metrics[f'coverage_ar1_corrected_n{n}'] = r['cov_ar1_on']
        metrics[f'coverage_ar1_uncorrected_n{n}'] = r['cov_ar1_off']
        metrics[f'usable_fraction_n{n}'] = min(r['usable'], r['ar1_usable'])

    png = plot(rows, nominal_cov)
    print(f'plot: {png}')
    print('coverage_ar1_rho0.6 is the MINIMUM over N >= 4 (pooled value reported as '
          'coverage_ar1_rho0.6_pooled_n_ge_4)')
    print(f'wall time {time.perf_counter() - t_start:.1f} s')
    emit('estimator_accuracy', metrics, {
        'rmse_over_crlb_max_n_ge_4': (metrics['rmse_over_crlb_max_n_ge_4'], '<=', 1.10),
        'coverage_ar1_rho0.6': (metrics['coverage_ar1_rho0.6'], '>=', 0.95),
    })


def _chi2_3_cdf(x: float) -> float:
    """P(chi2_3 < x) in closed form."""
    from math import erf, exp, pi, sqrt
    s = sqrt(x)
    return erf(s / sqrt(2.0)) - sqrt(2.0 / pi) * s * exp(-x / 2.0)


def plot(rows: list[dict], nominal_cov: float) -> Path:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    OUT.mkdir(parents=True, exist_ok=True)
    n = np.array([r['n'] for r in rows], dtype=float)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    ax1.loglog(n, [r['rmse_m'] * 1e3 for r in rows], 'o-', label='continuous ML, RMSE (Gaussian)')
    ax1.loglog(n, [r['ar1_rmse_m'] * 1e3 for r in rows], 's-', alpha=0.7,
               label=f'continuous ML, RMSE (AR(1) rho={RHO})')
    ax1.loglog(n, [r['crlb_m'] * 1e3 for r in rows], 'k--', label='Cramer-Rao bound (Gaussian)')
    ax1.loglog(n, rows[0]['crlb_m'] * 1e3 / np.sqrt(n), ':', color='gray', label=r'$1/\sqrt{N}$ (from N=1 CRLB)')
    ax1.set_xlabel('N frames')
    ax1.set_ylabel('3-D error [mm]')
    ax1.set_title(f'pool rig, sigma = {SIGMA_PX:g} px')
    ax1.grid(True, which='both', alpha=0.3)
    ax1.legend(fontsize=8)
    ax2.semilogx(n, [r['cov_gauss'] for r in rows], 'o-', label='Gaussian (independent)')
    ax2.semilogx(n, [r['cov_ar1_on'] for r in rows], 's-', label=f'AR(1) rho={RHO}, correction on')
    ax2.semilogx(n, [r['cov_ar1_off'] for r in rows], '^-', label=f'AR(1) rho={RHO}, correction off')
    ax2.axhline(nominal_cov, color='k', ls='--', label=f'nominal (Gaussian posterior) {nominal_cov:.3f}')
    ax2.axhline(0.95, color='r', ls=':', label='target 0.95')
    ax2.set_xlabel('N frames')
    ax2.set_ylabel(f'box coverage (tau = {TAU})')
    lowest = min(min(r['cov_ar1_off'], r['cov_ar1_on'], r['cov_gauss']) for r in rows)
    ax2.set_ylim(min(0.6, lowest - 0.05), 1.01)
    ax2.grid(True, which='both', alpha=0.3)
    ax2.legend(fontsize=8, loc='lower left')
    for ax in (ax1, ax2):
        ax.set_xticks(n)
        ax.set_xticklabels([str(int(v)) for v in n])
    fig.tight_layout()
    path = OUT / 'estimator_accuracy.png'
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


if __name__ == '__main__':
    main()
