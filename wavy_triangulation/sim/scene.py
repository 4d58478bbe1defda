"""Airborne scene for the renderer: textured planar targets under a plain sky.

A ray that leaves the water either meets the nearest target (bilinear texture
lookup, ``cv2.remap``) or the sky; a ray totally reflected at the surface
(outside Snell's window) sees the dark water below. Textures are grey float
images in [0, 1]; the default is a real photograph bundled with matplotlib
(``grace_hopper.jpg``), so nothing is downloaded at run time.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from ..geometry._checks import finite_array, unit_vector


def bundled_texture(name: str = 'grace_hopper.jpg') -> np.ndarray:
    """A grey texture (H, W) float32 in [0, 1] from matplotlib's bundled sample data."""
    from matplotlib import cbook

    with cbook.get_sample_data(name) as handle:
        data = np.frombuffer(handle.read(), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise ValueError(f'bundled texture {name!r} could not be decoded')
    return image.astype(np.float32) / 255.0


@dataclass(frozen=True)
class PlanarTarget:
    """A textured rectangle in the rig frame.

    Attributes:
        center: (3,) centre (m). normal: (3,) facing the water (down).
        u_axis: (3,) direction of the texture's columns (projected to the plane).
        size: (width, height) in metres. texture: (H, W) grey image in [0, 1].
    """

    center: np.ndarray
    size: tuple[float, float]
    texture: np.ndarray
    normal: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -1.0]))
    u_axis: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))

    def __post_init__(self) -> None:
        object.__setattr__(self, 'center', finite_array(self.center, name='PlanarTarget.center', shape=(3,)))
        n = unit_vector(self.normal, name='PlanarTarget.normal')
        u = finite_array(self.u_axis, name='PlanarTarget.u_axis', shape=(3,))
        u = u - (u @ n) * n
        if np.linalg.norm(u) < 1e-9:
            raise ValueError('PlanarTarget.u_axis must not be parallel to the normal')
        object.__setattr__(self, 'normal', n)
        object.__setattr__(self, 'u_axis', u / np.linalg.norm(u))
        w, h = (float(v) for v in self.size)
        if not (w > 0 and h > 0):
            raise ValueError(f'PlanarTarget.size must be two positive lengths, got {self.size}')
        object.__setattr__(self, 'size', (w, h))
        tex = np.asarray(self.texture, dtype=np.float32)
        if tex.ndim != 2 or min(tex.shape) < 2 or not np.isfinite(tex).all():
            raise ValueError(f'PlanarTarget.texture must be a finite 2-D grey image, got shape {tex.shape}')
        object.__setattr__(self, 'texture', tex)

    @property
    def v_axis(self) -> np.ndarray:
        return np.cross(self.normal, self.u_axis)

    def texture_coordinates(self, points: np.ndarray) -> np.ndarray:
        """Texture pixel coordinates (..., 2) (column, row) of points (..., 3) on the plane."""
        rel = points - self.center
        h_px, w_px = self.texture.shape
        u = (rel @ self.u_axis / self.size[0] + 0.5) * w_px - 0.5
        v = (rel @ self.v_axis / self.size[1] + 0.5) * h_px - 0.5
        return np.stack([u, v], axis=-1)

    def hit(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance along each ray (...) to the target (inf where missed) and the hit points (..., 3)."""
        denom = directions @ self.normal
        with np.errstate(divide='ignore', invalid='ignore'):
            lam = ((self.center - origins) @ self.normal) / denom
        pts = origins + lam[..., None] * directions
        rel = pts - self.center
        inside = (np.abs(rel @ self.u_axis) <= 0.5 * self.size[0]) & (np.abs(rel @ self.v_axis) <= 0.5 * self.size[1])
        ok = inside & (lam > 0) & np.isfinite(lam)
        return np.where(ok, lam, np.inf), pts

    def sample(self, points: np.ndarray) -> np.ndarray:
        """Bilinear texture values (...) at points (..., 3) on the target."""
        uv = self.texture_coordinates(points).astype(np.float32).reshape(-1, 2)
        n = len(uv)
        width = 1024  # cv2.remap maps must stay below 32767 rows/columns
        padded = np.zeros((-(-n // width) * width, 2), dtype=np.float32)
        padded[:n] = uv
        grid = padded.reshape(-1, width, 2)
        out = cv2.remap(self.texture, grid[..., 0], grid[..., 1], interpolation=cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE)
        return out.reshape(-1)[:n].reshape(points.shape[:-1])


@dataclass(frozen=True)
class Scene:
    """Targets, sky and the dark water seen beyond Snell's window (brightness in [0, 1])."""

    targets: Sequence[PlanarTarget]
    sky: float = 0.9
    dark_water: float = 0.06

    def shade(self, origins: np.ndarray, directions: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """Brightness (...) seen along air rays; invalid rays see the dark water."""
        out = np.full(valid.shape, self.sky, dtype=np.float32)
        best = np.full(valid.shape, np.inf)
        o = np.where(valid[..., None], origins, 0.0)
        d = np.where(valid[..., None], directions, np.array([0.0, 0.0, 1.0]))
        for target in self.targets:  # a handful of targets: loop over targets, not rays
            lam, pts = target.hit(o, d)
            nearer = lam < best
            if nearer.any():
                out[nearer] = target.sample(pts[nearer])
                best = np.where(nearer, lam, best)
        out[~valid] = self.dark_water
        return out
