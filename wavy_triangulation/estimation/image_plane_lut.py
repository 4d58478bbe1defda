"""Algorithm 2 of Alterman et al. 2017: estimation from probabilities in the images.

The flat projections ``x_flat^(i)(X)`` of every voxel centre are pre-computed
once per rig as a look-up table (System Specification of Algorithm 2); each
frame then adds, for every view ``i``, the per-measurement cost of the residual
``x_flat^(i)(X) - x^(i)(t)`` to the running volume (eq. 25-32)::

    S(X) <- S(X) + sum_i c_i(x_flat^(i)(X) - x^(i)(t))

with ``c_i(r) = r^T Sigma_i^-1 r`` for the Gaussian (eq. 29-30, 32) and twice
the relative negative log-likelihood of the long-tail mixture (eq. 40), so
``S = -2 log L + const`` (eq. 26-28) in both cases. The ML voxel is the
arg-min of ``S`` (eq. 31) and ``Psi = {X : S(X) - S(A_hat) < log tau^-2}``
(eq. 33); see :func:`voxel_grid.estimate_from_cost`. One new stereo frame of a
track costs one pass over the LUT (:meth:`ImagePlaneLUT.accumulate`).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..geometry import RefractiveCamera
from .distortion_model import DistortionKind, DistortionModel
from .track_estimate import TrackEstimate
from .voxel_grid import CostVolume, FrameAccumulation, VoxelGrid, estimate_from_cost

_PROJECT_CHUNK = 1 << 18  # voxel centres projected per call (bounds the projector's temporaries)


def check_rig(cameras: object, grid: object, owner: str) -> tuple[list[RefractiveCamera], VoxelGrid]:
    """Validate the cameras (non-empty sequence of RefractiveCamera) and the grid."""
    cams = list(cameras) if isinstance(cameras, Sequence) else None
    if not cams or not all(isinstance(c, RefractiveCamera) for c in cams):
        raise ValueError(f'{owner}: cameras must be a non-empty sequence of RefractiveCamera, got {cameras!r}')
    if not isinstance(grid, VoxelGrid):
        raise ValueError(f'{owner}: grid must be a VoxelGrid, got {grid!r}')
    return cams, grid


class ImagePlaneLUT(FrameAccumulation):
    """Algorithm 2 on a fixed rig and voxel grid.

    Attributes:
        cameras: the V refractive cameras.
        grid: the voxel grid of candidate positions (N voxels).
        flat: (V, N, 2) flat projections ``x_flat^(i)(X)`` of the voxel centres
            (px; 0 where not visible).
        visible: (V, N) whether the centre projects through the flat WAI into
            view ``i`` (a valid light path; the pixel may be off the sensor,
            where a distorted measurement can still come from). Voxels not
            visible in a view that measured the frame get ``S = inf``.
    """

    def __init__(self, cameras: Sequence[RefractiveCamera], grid: VoxelGrid) -> None:
        self.cameras, self.grid = check_rig(cameras, grid, 'ImagePlaneLUT')
        centres = grid.centers()
        n_views, n = len(self.cameras), grid.size
        self.flat = np.zeros((n_views, n, 2))
        self.visible = np.zeros((n_views, n), dtype=bool)
        for v, cam in enumerate(self.cameras):
            for start in range(0, n, _PROJECT_CHUNK):
                proj = cam.project(centres[start:start + _PROJECT_CHUNK])
                ok = proj.valid & np.all(np.isfinite(proj.pixels), axis=-1)
                self.visible[v, start:start + len(ok)] = ok
                self.flat[v, start:start + len(ok)] = np.where(ok[:, None], proj.pixels, 0.0)
        self._u = np.ascontiguousarray(self.flat[..., 0])  # (V, N) components for the Gaussian hot path
        self._v = np.ascontiguousarray(self.flat[..., 1])
        self.flat.setflags(write=False)
        self.visible.setflags(write=False)

    @property
    def n_views(self) -> int:
        return len(self.cameras)

    def new_volume(self) -> CostVolume:
        """An empty running ``S`` for one track."""
        return CostVolume.empty(self.grid.size, self.n_views)

    def accumulate(self, volume: CostVolume | None, pixels: np.ndarray,
                   models: Sequence[DistortionModel]) -> CostVolume:
        """Add one frame (V, 2) to ``volume`` in place (a new one if None) and return it.

        A view whose pixel is NaN/inf is skipped and ``nan_input`` is set.
        """
        px, mods, vol, finite = self._prepare_frame(volume, pixels, models)
        for v in np.nonzero(finite)[0]:
            if vol.view_frames[v] == 0:  # the first frame of a view: voxels it cannot see leave the volume
                vol.values[~self.visible[v]] = np.inf
            self._add_cost(vol.values, v, px[v], mods[v])
        vol.record(finite, mods)
        return vol

    def _add_cost(self, values: np.ndarray, view: int, pixel: np.ndarray, model: DistortionModel) -> None:
        """``values += c(x_flat^(view)(X) - pixel)`` (one pass over the LUT)."""
        if model.kind is not DistortionKind.GAUSSIAN and model.alpha < 1.0:
            values += model.cost(self.flat[view] - pixel)
            return
        p = model.precision  # Gaussian: r^T Sigma^-1 r, in place on the LUT's contiguous components
        du = np.subtract(self._u[view], pixel[0])
        dv = np.subtract(self._v[view], pixel[1])
        values += p[0, 0] * (du * du) + p[1, 1] * (dv * dv) + (2.0 * p[0, 1]) * (du * dv)

    def cost_volume(self, pixels: np.ndarray, models: Sequence[DistortionModel]) -> np.ndarray:
        """``S(X)`` (N,) of eq. 32 over frames (F, V, 2) and views; inf where a measuring view cannot see X."""
        return self.accumulate_frames(None, pixels, models).values

    def estimate_from(self, volume: CostVolume, *, tau: float = 0.01) -> TrackEstimate:
        """ML point, box and status of an accumulated volume (:func:`estimate_from_cost`).

        The sub-voxel fit uses the LUT's flat pixels, whitened by the models, as coordinates.
        """
        metric = volume.pixel_metric()
        return estimate_from_cost(self.grid, volume, tau=tau,
                                  coordinates=lambda idx: np.einsum('vij,vkj->kvi', metric, self.flat[:, idx]))

