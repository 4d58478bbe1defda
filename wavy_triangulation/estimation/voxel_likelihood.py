"""Algorithm 1 of Alterman et al. 2017: estimation using a 3D likelihood function.

For each frame ``t`` and view ``i`` the image-domain PDF
``p(x_flat | x(t)) ~ p(x(t) | x_flat)`` (eq. 13-15; the long-tail mixture of
eq. 40 when the model is one) is sampled on a regular pixel grid around the
measured ``x(t)``. Every sample pixel is back-projected through the flat WAI to
its airborne line of sight, and all points of that LOS get the sample's
probability (eq. 16-18: "a probability in 2D induces a score ``l_t(X)`` in
3D"). The LOSs are marched through the voxel volume (steps <= voxel/2), which
turns the sampled point cloud into a voxel volume ``log l_t^(i)(X)``
("between these cloud points, we interpolate"):

* ``splat='linear'`` (default): each voxel takes the sample whose LOS passes
  closest to its centre, interpolated linearly towards the neighbouring
  sample LOSs (the centre's offset from the winning LOS expressed in steps of
  the sample grid): ``log p(x_flat^(i)(centre) | x(t))`` to O(step^2);
* ``splat='nearest'``: the value of that closest LOS alone (error O(step):
  about 0.25 in ``log l`` at 4 sigma for a 0.5 px step, which moves the weakly
  determined depth of few frames by voxels);
* ``splat='max'``: each voxel keeps the largest value of the LOSs crossing it
  (the PDF dilated by the voxel's footprint: flatter peaks and a depth plateau
  of about ``voxel / convergence angle``).

Voxels no sampled LOS reaches get the smallest sampled value (the outermost
ring of the core Gaussian, or of the mixture's tail). Logs are summed over
frames and views (eq. 19-22), the ML voxel is eq. 23 and the box is eq. 24:
``L/L_max > tau`` <=> ``-2 log L - (-2 log L_max) < 2 log(1/tau)``, so the volume
is kept as ``S = -2 log L`` and shares :func:`voxel_grid.estimate_from_cost`
with Algorithm 2. Slow by design: the baseline of the LUT and continuous estimators.
"""
from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from ..geometry import RefractiveCamera
from .distortion_model import DistortionKind, DistortionModel
from .image_plane_lut import check_rig
from .track_estimate import TrackEstimate
from .voxel_grid import CostVolume, FrameAccumulation, VoxelGrid, estimate_from_cost

_RAY_BITS = 22  # 'nearest' splat key: quantised distance << _RAY_BITS | sample index
_DIST_LEVELS = (1 << 40) - 1


def _positive(value: float, name: str) -> float:
    v = float(value)
    if not np.isfinite(v) or v <= 0.0:
        raise ValueError(f'VoxelLikelihood.{name} must be finite and > 0, got {value!r}')
    return v


class VoxelLikelihood(FrameAccumulation):
    """Algorithm 1 on a fixed rig and voxel grid.

    Args:
        cameras: the V refractive cameras.
        grid: voxel grid of candidate positions (N voxels).
        sample_step_px: pixel spacing of the samples of the core PDF.
        extent_sigmas: the core samples fill the ellipse ``r^T Sigma^-1 r <= extent^2``.
        tail_step_px: pixel spacing of the coarser samples of a mixture's tail.
        tail_extent_sigmas: the tail samples fill ``r^T P^-1 r <= extent^2`` (P of eq. 40).
        march_step: step along each LOS (m), at most (default) ``voxel / 2``.
        splat: ``'linear'``, ``'nearest'`` or ``'max'`` (module docstring).
        chunk_points: LOS points processed at once (bounds memory).
    """

    def __init__(self, cameras: Sequence[RefractiveCamera], grid: VoxelGrid, *, sample_step_px: float = 0.5,
                 extent_sigmas: float = 6.0, tail_step_px: float = 2.0, tail_extent_sigmas: float = 3.0,
                 march_step: float | None = None, splat: str = 'linear', chunk_points: int = 1 << 19) -> None:
        self.cameras, self.grid = check_rig(cameras, grid, 'VoxelLikelihood')
        self.sample_step_px = _positive(sample_step_px, 'sample_step_px')
        self.extent_sigmas = _positive(extent_sigmas, 'extent_sigmas')
        self.tail_step_px = _positive(tail_step_px, 'tail_step_px')
        self.tail_extent_sigmas = _positive(tail_extent_sigmas, 'tail_extent_sigmas')
        step = 0.5 * grid.voxel if march_step is None else _positive(march_step, 'march_step')
        if step > 0.5 * grid.voxel * (1.0 + 1e-12):
            raise ValueError(f'VoxelLikelihood.march_step must be <= voxel/2 = {0.5 * grid.voxel} m, got {step}')
        self.march_step = step
        if splat not in ('linear', 'nearest', 'max'):
            raise ValueError(f"VoxelLikelihood.splat must be 'linear', 'nearest' or 'max', got {splat!r}")
        self.splat = splat
        if int(chunk_points) < 1024:
            raise ValueError(f'VoxelLikelihood.chunk_points must be >= 1024, got {chunk_points!r}')
        self.chunk_points = int(chunk_points)

    @property
    def n_views(self) -> int:
        return len(self.cameras)

    # ----------------------------------------------------------- sampling
    def samples(self, model: DistortionModel) -> tuple[np.ndarray, np.ndarray]:
        """Sample offsets ``x_flat - x(t)`` (K, 2) px and their ``log p`` (K,) relative to the peak (eq. 15).

        ``log p = -cost/2`` (``DistortionModel.cost`` is on the scale of ``S``).
        """
        offsets, logp, _ = self._sample_set(model)
        return offsets, logp

    def _sample_set(self, model: DistortionModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`samples` plus each sample's grid neighbours (K, 2 axes, 2 sides -/+), -1 where none."""
        cov = model.covariance
        tail_cov = np.diag(np.diag(cov)) * model.tail_scale ** 2
        tail = model.kind is DistortionKind.MIXTURE and model.alpha < 1.0
        expected = np.pi * self.extent_sigmas ** 2 * np.sqrt(np.linalg.det(cov)) / self.sample_step_px ** 2
        if tail:
            expected += np.pi * self.tail_extent_sigmas ** 2 * np.sqrt(np.linalg.det(tail_cov)) / self.tail_step_px ** 2
        if expected >= 0.9 * (1 << _RAY_BITS):
            raise ValueError(f'VoxelLikelihood.sample_step_px / tail_step_px: about {expected:.3g} samples per view '
                             f'is too many (max {1 << _RAY_BITS}); use a coarser step or a smaller extent')
        offsets, coords = _ellipse_grid(cov, self.extent_sigmas, self.sample_step_px)
        neighbours = _neighbours(coords, 0)
        if tail:
            t_off, t_coords = _ellipse_grid(tail_cov, self.tail_extent_sigmas, self.tail_step_px)
            keep = model.mahalanobis2(t_off) > self.extent_sigmas ** 2
            neighbours = np.concatenate([neighbours, _neighbours(t_coords[keep], len(offsets))])
            offsets = np.concatenate([offsets, t_off[keep]])
        return offsets, -0.5 * model.cost(offsets), neighbours

    # ------------------------------------------------------------ marching
    def _march(self, origins: np.ndarray, directions: np.ndarray,
               ) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray | None]]:
        """March rays (R, 3) through the grid box in steps <= ``march_step``.

        Yields, chunk by chunk, (M,) ray index, flat voxel index and (except for
        ``'max'``) the squared distance of the LOS from the voxel centre.
        """
        grid = self.grid
        lo, hi = grid.lower, grid.extent_upper
        with np.errstate(divide='ignore', invalid='ignore'):
            inv = 1.0 / directions
            t1, t2 = (lo - origins) * inv, (hi - origins) * inv
        t1, t2 = np.where(np.isnan(t1), -np.inf, t1), np.where(np.isnan(t2), np.inf, t2)
        t_in = np.maximum(np.minimum(t1, t2).max(axis=1), 0.0)
        t_out = np.maximum(t1, t2).min(axis=1)
        length = np.where(np.isfinite(t_out) & (t_out > t_in), t_out - t_in, 0.0)
        count = np.where(length > 0.0, np.ceil(length / self.march_step), 0).astype(np.int64)
        ends = np.cumsum(count)
        shape = np.asarray(grid.shape)
        start = 0
        while start < len(count):
            stop = int(np.searchsorted(ends, (ends[start - 1] if start else 0) + self.chunk_points, 'right'))
            stop = max(stop, start + 1)
            n = count[start:stop]
            ray = np.repeat(np.arange(start, stop), n)
            k = np.arange(len(ray)) - np.repeat(np.cumsum(n) - n, n)
            t = t_in[ray] + (k + 0.5) * (length[ray] / count[ray])
            points = origins[ray] + t[:, None] * directions[ray]
            ijk = np.clip(np.floor((points - lo) / grid.voxel).astype(np.int64), 0, shape - 1)
            voxel = (ijk[:, 0] * shape[1] + ijk[:, 1]) * shape[2] + ijk[:, 2]
            if self.splat != 'max':
                w = lo + (ijk + 0.5) * grid.voxel - points
                along = np.einsum('ij,ij->i', w, directions[ray])
                d2 = np.einsum('ij,ij->i', w, w) - along * along
                yield ray, voxel, d2
            else:
                yield ray, voxel, None
            start = stop

    def view_log_likelihood(self, view: int, pixel: np.ndarray, model: DistortionModel) -> np.ndarray:
        """``log l_t^(i)(X)`` (N,) of one finite measurement ``pixel`` (2,) of ``view`` (eq. 16-18)."""
        return self._view_log_likelihood(view, pixel, model)[0]

    def _view_log_likelihood(self, view: int, pixel: np.ndarray, model: DistortionModel,
                             ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`view_log_likelihood` and the voxels (N,) bool whose centre is outside the sampled cone."""
        offsets, logp, neighbours = self._sample_set(model)
        rays = self.cameras[view].backproject(np.asarray(pixel, dtype=np.float64) + offsets)
        ok = rays.valid & np.all(np.isfinite(rays.directions), axis=-1) & np.all(np.isfinite(rays.origins), axis=-1)
        sample = np.nonzero(ok)[0]
        floor = float(logp.min())
        n = self.grid.size
        if self.splat == 'max':
            best = np.full(n, -np.inf)
            for ray, voxel, _ in self._march(rays.origins[sample], rays.directions[sample]):
                np.maximum.at(best, voxel, logp[sample[ray]])
            return np.where(np.isfinite(best), best, floor), ~(best > floor)
        key = np.full(n, np.iinfo(np.int64).max)
        d2_max = 0.75 * self.grid.voxel ** 2  # a LOS crossing a voxel passes within its half-diagonal
        for ray, voxel, d2 in self._march(rays.origins[sample], rays.directions[sample]):
            q = (np.clip(d2 / d2_max, 0.0, 1.0) * _DIST_LEVELS).astype(np.int64)
            np.minimum.at(key, voxel, (q << _RAY_BITS) | sample[ray])
        reached = np.nonzero(key != np.iinfo(np.int64).max)[0]
        winner = key[reached] & ((1 << _RAY_BITS) - 1)
        out = np.full(n, floor)
        out[reached] = logp[winner]
        clipped = out <= floor
        if self.splat == 'linear':
            centres = self.grid.lower + (np.column_stack(np.unravel_index(reached, self.grid.shape)) + 0.5) \
                * self.grid.voxel
            neighbours = np.where(neighbours >= 0, neighbours, len(ok))  # sentinel: an invalid ray
            ok_ext = np.append(ok, False)
            neighbours = np.where(ok_ext[neighbours], neighbours, -1)
            correction, outside = _interpolation(centres, winner, rays.origins, rays.directions, logp, neighbours)
            out[reached] += correction
            clipped[reached] |= outside
        return out, clipped

    # ---------------------------------------------------------- estimation
    def new_volume(self) -> CostVolume:
        """An empty running ``S = -2 log L`` for one track."""
        return CostVolume.empty(self.grid.size, self.n_views)

    def accumulate(self, volume: CostVolume | None, pixels: np.ndarray,
                   models: Sequence[DistortionModel]) -> CostVolume:
        """Multiply one frame's ``l_t^(i)`` (V views, pixels (V, 2)) into ``volume`` in place (eq. 22)."""
        px, mods, vol, finite = self._prepare_frame(volume, pixels, models)
        if vol.clipped is None:
            vol.clipped = np.zeros(self.grid.size, dtype=bool)
        for v in np.nonzero(finite)[0]:
            logl, clipped = self._view_log_likelihood(int(v), px[v], mods[v])
            vol.values -= 2.0 * logl
            vol.clipped |= clipped
        vol.record(finite, mods)
        return vol

    def log_likelihood_volume(self, pixels: np.ndarray, models: Sequence[DistortionModel]) -> np.ndarray:
        """``log L(X)`` (N,) of eq. 22 over frames (F, V, 2) and views, relative to each sample peak."""
        return -0.5 * self.accumulate_frames(None, pixels, models).values

    def estimate_from(self, volume: CostVolume, *, tau: float = 0.01) -> TrackEstimate:
        """ML point (eq. 23), box (eq. 24) and status of an accumulated volume.

        The sub-voxel fit projects the few voxel centres it uses (whitened flat pixels as coordinates).
        """
        metric = volume.pixel_metric()
        grid = self.grid

        def coordinates(idx: np.ndarray) -> np.ndarray:
            centres = grid.lower + (np.column_stack(np.unravel_index(idx, grid.shape)) + 0.5) * grid.voxel
            flat = np.stack([cam.project(centres).pixels for cam in self.cameras])  # (V, K, 2)
            return np.einsum('vij,vkj->kvi', metric, flat)

        return estimate_from_cost(self.grid, volume, tau=tau, coordinates=coordinates)



def _ellipse_grid(cov: np.ndarray, extent: float, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Grid points (K, 2) of spacing ``step`` inside ``r^T cov^-1 r <= extent^2`` (always holds 0) and
    their integer grid coordinates (K, 2)."""
    half = np.floor(extent * np.sqrt(np.diag(cov)) / step)
    coords = np.stack(np.meshgrid(*[np.arange(-h, h + 1) for h in half], indexing='ij'), axis=-1).reshape(-1, 2)
    grid = coords * step
    m2 = np.einsum('ki,ij,kj->k', grid, np.linalg.inv(cov), grid)
    keep = m2 <= extent ** 2 * (1.0 + 1e-12)
    return grid[keep], coords[keep].astype(np.int64)


def _neighbours(coords: np.ndarray, base: int) -> np.ndarray:
    """Sample ids (K, 2 axes, 2 sides -/+) of each grid point's four neighbours (-1 where absent)."""
    c = coords - coords.min(axis=0) + 1
    table = np.full(tuple(c.max(axis=0) + 2), -1, dtype=np.int64)
    table[c[:, 0], c[:, 1]] = base + np.arange(len(c))
    out = np.empty((len(c), 2, 2), dtype=np.int64)
    for axis in range(2):
        for side, shift in enumerate((-1, 1)):
            moved = c.copy()
            moved[:, axis] += shift
            out[:, axis, side] = table[moved[:, 0], moved[:, 1]]
    return out


def _interpolation(centres: np.ndarray, winner: np.ndarray, origins: np.ndarray, directions: np.ndarray,
                   logp: np.ndarray, neighbours: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Correction (M,) of the nearest LOS's ``log p`` to the voxel centres (M, 3): linear interpolation,
    and (M,) whether the centre lies more than a step beyond the winning LOS (outside the sampled cone).

    The centre's offset from the winning LOS is expressed in the steps to the
    neighbouring sample LOSs (measured in the plane through the centre normal
    to the winning LOS), and ``log p`` is interpolated linearly along each
    sample-grid axis from the neighbour on that side (extrapolated from the
    other side when it is missing). Error O(step^2) instead of O(step).
    """
    o, d = origins[winner], directions[winner]
    foot = o + np.einsum('ij,ij->i', centres - o, d)[:, None] * d
    rel = centres - foot
    steps, slopes = [], []
    for axis in range(2):
        minus, plus = neighbours[winner, axis, 0], neighbours[winner, axis, 1]
        use = np.where(plus >= 0, plus, minus)
        sign = np.where(plus >= 0, 1.0, -1.0)
        o_k, d_k = origins[use], directions[use]
        t = np.einsum('ij,ij->i', centres - o_k, d) / np.einsum('ij,ij->i', d_k, d)
        e = np.where((use >= 0)[:, None], o_k + t[:, None] * d_k - foot, 0.0) * sign[:, None]  # one + step
        steps.append(e)
        base = logp[winner]
        slope_p = np.where(plus >= 0, logp[plus] - base, np.nan)
        slope_m = np.where(minus >= 0, base - logp[minus], np.nan)
        slopes.append((slope_m, slope_p))
    e_u, e_v = steps
    g = np.stack([np.stack([np.einsum('ij,ij->i', e_u, e_u), np.einsum('ij,ij->i', e_u, e_v)], -1),
                  np.stack([np.einsum('ij,ij->i', e_u, e_v), np.einsum('ij,ij->i', e_v, e_v)], -1)], -2)
    rhs = np.stack([np.einsum('ij,ij->i', e_u, rel), np.einsum('ij,ij->i', e_v, rel)], -1)
    ridge = 1e-12 * (g[:, 0, 0] + g[:, 1, 1]) + 1e-300
    frac = np.linalg.solve(g + ridge[:, None, None] * np.eye(2), rhs[..., None])[..., 0]
    outside = np.any(np.abs(frac) > 1.0, axis=-1)
    frac = np.clip(frac, -1.0, 1.0)
    out = np.zeros(len(winner))
    for axis, (slope_m, slope_p) in enumerate(slopes):
        f = frac[:, axis]
        first, second = np.where(f >= 0, slope_p, slope_m), np.where(f >= 0, slope_m, slope_p)
        slope = np.where(np.isfinite(first), first, second)
        out += np.where(np.isfinite(slope), f * slope, 0.0)
    return out, outside
