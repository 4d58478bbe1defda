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

from ..errors import InputError

from ..geometry.checks import finite_array, unit_vector


def bundled_texture(name: str = 'grace_hopper.jpg') -> np.ndarray:
    """A grey texture (H, W) float32 in [0, 1] from matplotlib's bundled sample data."""
    from matplotlib import cbook

    with cbook.get_sample_data(name) as handle:
        data = np.frombuffer(handle.read(), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise InputError(f'bundled texture {name!r} could not be decoded')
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
            raise InputError('PlanarTarget.u_axis must not be parallel to the normal')
        object.__setattr__(self, 'normal', n)
        object.__setattr__(self, 'u_axis', u / np.linalg.norm(u))
        w, h = (float(v) for v in self.size)
        if not (w > 0 and h > 0):
            raise InputError(f'PlanarTarget.size must be two positive lengths, got {self.size}')
        object.__setattr__(self, 'size', (w, h))
        tex = np.asarray(self.texture, dtype=np.float32)
        if tex.ndim != 2 or min(tex.shape) < 2 or not np.isfinite(tex).all():
            raise InputError(f'PlanarTarget.texture must be a finite 2-D grey image, got shape {tex.shape}')
        object.__setattr__(self, 'texture', tex)

    def placed(self, pose: np.ndarray) -> 'PlanarTarget':
        """This target moved to ``pose`` = [x, y, z, roll, pitch, yaw] (metres, degrees): facing
        down and along +x turned by ``Rz(yaw) Ry(pitch) Rx(roll)``."""
        from ..rig import rotation_from_rpy

        rot = rotation_from_rpy(np.radians(np.asarray(pose[3:], dtype=float)))
        return PlanarTarget(center=np.asarray(pose[:3], dtype=float), size=self.size, texture=self.texture,
                            normal=rot @ np.array([0.0, 0.0, -1.0]), u_axis=rot @ np.array([1.0, 0.0, 0.0]))

    @property
    def v_axis(self) -> np.ndarray:
        return np.cross(self.normal, self.u_axis)

    def texture_coordinates(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Texture pixel coordinates (..., 2) (column, row) of in-plane coordinates ``a`` (along
        ``u_axis``) and ``b`` (along ``v_axis``), metres from the centre."""
        h_px, w_px = self.texture.shape
        return np.stack([(a / self.size[0] + 0.5) * w_px - 0.5, (b / self.size[1] + 0.5) * h_px - 0.5], axis=-1)

    def hit(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Distance parameter along each ray (...) to the target (inf where missed) and the
        in-plane coordinates ``(a, b)`` of the hits. Directions need not be unit."""
        return self.hit_projected(projections(origins, directions, self.normal, self.u_axis))

    def hit_projected(self, proj: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`hit` from the rays' :func:`projections` on this target's normal and axes (targets
        that share them, e.g. every board facing straight down, share the projections)."""
        on, dn, ou, du, ov, dv = proj
        c = self.center
        with np.errstate(divide='ignore', invalid='ignore'):
            lam = (c @ self.normal - on) / dn
            a = ou + lam * du - c @ self.u_axis
            b = ov + lam * dv - c @ self.v_axis
        ok = (np.abs(a) <= 0.5 * self.size[0]) & (np.abs(b) <= 0.5 * self.size[1]) & (lam > 0) & np.isfinite(lam)
        return np.where(ok, lam, np.inf), a, b

    def sample(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Bilinear texture values (...) at in-plane coordinates ``(a, b)`` (see :meth:`hit`)."""
        uv = self.texture_coordinates(a, b).astype(np.float32).reshape(-1, 2)
        n = len(uv)
        width = 1024  # cv2.remap maps must stay below 32767 rows/columns
        padded = np.zeros((-(-n // width) * width, 2), dtype=np.float32)
        padded[:n] = uv
        grid = padded.reshape(-1, width, 2)
        out = cv2.remap(self.texture, grid[..., 0], grid[..., 1], interpolation=cv2.INTER_LINEAR,
                        borderMode=cv2.BORDER_REPLICATE)
        return out.reshape(-1)[:n].reshape(np.shape(a))


def projections(origins: np.ndarray, directions: np.ndarray, normal: np.ndarray, u_axis: np.ndarray
                ) -> tuple[np.ndarray, ...]:
    """Rays' origins and directions projected on a target's ``normal``, ``u_axis`` and ``v_axis``
    (``normal x u_axis``): what :meth:`PlanarTarget.hit_projected` needs."""
    v_axis = np.cross(normal, u_axis)
    return (origins @ normal, directions @ normal, origins @ u_axis, directions @ u_axis, origins @ v_axis,
            directions @ v_axis)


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
        shared: dict[bytes, tuple[np.ndarray, ...]] = {}  # per (normal, u_axis): boards alike share the projections
        for target in self.targets:  # a handful of targets: loop over targets, not rays
            key = target.normal.tobytes() + target.u_axis.tobytes()
            if key not in shared:
                shared[key] = projections(origins, directions, target.normal, target.u_axis)
            lam, a, b = target.hit_projected(shared[key])
            nearer = (lam < best) & valid
            if nearer.any():
                out[nearer] = target.sample(a[nearer], b[nearer])
                best = np.where(nearer, lam, best)
        out[~valid] = self.dark_water
        return out
