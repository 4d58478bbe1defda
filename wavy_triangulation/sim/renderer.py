"""Ray-traced images of an airborne scene seen from under a wavy surface.

Every pixel is split into ``supersample^2`` sub-pixel rays (box-filter
antialiasing), each traced through lens, port, water and the wavy surface
(``ray_tracer.trace_camera``) into the scene (``scene.Scene``). Sensor noise is
additive Gaussian before 8-bit quantisation. Work is done in bands of rows so
memory stays bounded for large images.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError

from ..geometry import RefractiveCamera
from .ray_field import interpolated_rays, lattice_pixels
from .ray_tracer import HeightField, trace_water_rays
from .scene import Scene

_BAND_RAYS = 1 << 18


@dataclass(frozen=True)
class RenderSettings:
    """``supersample`` rays per pixel side, ``noise_sigma`` (fraction of full scale), and
    ``trace_step``: pixels between exactly traced rays (1 traces every sample, see ``ray_field``)."""

    supersample: int = 2
    noise_sigma: float = 0.01
    trace_step: int = 4

    def __post_init__(self) -> None:
        if int(self.trace_step) < 1:
            raise ParameterError(f'RenderSettings.trace_step must be >= 1, got {self.trace_step}')
        if int(self.supersample) < 1:
            raise ParameterError(f'RenderSettings.supersample must be >= 1, got {self.supersample}')
        if not 0.0 <= float(self.noise_sigma) < 1.0:
            raise ParameterError(f'RenderSettings.noise_sigma must be in [0, 1), got {self.noise_sigma}')


WaterRays = tuple[np.ndarray, np.ndarray, np.ndarray]


class RayCache:
    """The static part of every sub-pixel ray (lens and port), kept across frames of one camera.

    ``key`` names a set of pixels. At rest (``moving`` False) the rays of the first camera
    asked about a key are kept as :meth:`RefractiveCamera.water_rays` gives them and handed back
    to that same camera object (a static rig: the very computation of an uncached call, bit for
    bit); any other camera is served as if moving. A moving rig (``moving`` True) brings a new
    camera object every frame, the same lens and housing in a new pose: the port rays are kept
    in the camera frame, computed once per lens and housing, and only carried into the frame's
    pose, as ``water_rays`` does it; :meth:`water_rays_where` carries only the rays asked for.
    The result depends on the mode, never on which frames the cache saw before (render workers
    see frames in another order than a serial run). Cached objects are held, so an id is never
    taken for a camera that was freed."""

    def __init__(self, moving: bool = False) -> None:
        self.moving = bool(moving)
        self._bands: dict[tuple, tuple[RefractiveCamera, WaterRays]] = {}
        self._port: dict[tuple, tuple[object, object, WaterRays]] = {}

    def water_rays(self, camera: RefractiveCamera, pixels: np.ndarray, key: tuple) -> WaterRays:
        """The rays (origins, directions, valid) of ``pixels`` leaving ``camera``'s port, in its frame's world."""
        if not self.moving:
            held = self._bands.get(key)
            if held is None:
                rays = camera.water_rays(camera.lens.pixel_to_ray(pixels))
                self._bands[key] = (camera, rays)
                return rays
            if held[0] is camera:
                return held[1]
        o_cam, d_cam, ok = self._camera_frame(camera, pixels, key)
        return _carried(camera, o_cam, d_cam), d_cam @ camera.R_rig_cam.T, ok

    def water_rays_where(self, camera: RefractiveCamera, pixels: np.ndarray, key: tuple
                         ) -> Callable[[np.ndarray], WaterRays]:
        """A function of a mask over ``pixels`` giving :meth:`water_rays` of those only (at rest
        the cached rays, indexed; moving: only those carried into the pose)."""
        if not self.moving and (self._bands.get(key) is None or self._bands[key][0] is camera):
            rays = self.water_rays(camera, pixels, key)
            return lambda mask: (rays[0][mask], rays[1][mask], rays[2][mask])
        o_cam, d_cam, ok = self._camera_frame(camera, pixels, key)
        return lambda mask: (_carried(camera, o_cam[mask], d_cam[mask]), d_cam[mask] @ camera.R_rig_cam.T, ok[mask])

    def _camera_frame(self, camera: RefractiveCamera, pixels: np.ndarray, key: tuple) -> WaterRays:
        port = self._port.get(key)
        if port is None or port[0] is not camera.lens or port[1] is not camera.housing:
            port = (camera.lens, camera.housing, camera.housing.backproject(camera.lens.pixel_to_ray(pixels)))
            self._port[key] = port
        return port[2]


def _carried(camera: RefractiveCamera, o_cam: np.ndarray, d_cam: np.ndarray) -> np.ndarray:
    return o_cam @ camera.R_rig_cam.T + camera.t_rig_cam  # as RefractiveCamera.water_rays


def render(camera: RefractiveCamera, surface: HeightField, t: float, scene: Scene,
           settings: RenderSettings = RenderSettings(), rng: np.random.Generator | None = None,
           cache: RayCache | None = None) -> np.ndarray:
    """The (height, width) uint8 grey image of ``camera`` at time ``t``: :func:`render_radiance`
    then :func:`sensor_image`.

    Pass the same ``cache`` for every frame of a camera to trace lens and port once (also for
    a moving camera: the same lens and housing in each frame's pose, see :class:`RayCache`).
    """
    return sensor_image(render_radiance(camera, surface, t, scene, settings, cache), settings, rng)


def render_radiance(camera: RefractiveCamera, surface: HeightField, t: float, scene: Scene,
                    settings: RenderSettings = RenderSettings(), cache: RayCache | None = None) -> np.ndarray:
    """The noiseless (height, width) float32 image in [0, 1] (box-filtered sub-pixel rays).

    Deterministic (no random numbers), so frames can be rendered in any order or process and
    the sensor noise drawn afterwards, in frame order (:func:`sensor_image`)."""
    cache = cache or RayCache()
    if int(settings.trace_step) > 1:
        return _render_interpolated(camera, surface, t, scene, settings, cache)
    ss = int(settings.supersample)
    width, height = camera.lens.width, camera.lens.height
    offsets = (np.arange(ss) + 0.5) / ss - 0.5
    sub = np.stack(np.meshgrid(offsets, offsets), axis=-1).reshape(-1, 2)  # (ss^2, 2)
    rows_per_band = max(1, _BAND_RAYS // (width * ss * ss))
    image = np.empty((height, width), dtype=np.float32)
    cols = np.arange(width, dtype=np.float64)
    for r0 in range(0, height, rows_per_band):  # bands of rows, vectorised within
        rows = np.arange(r0, min(height, r0 + rows_per_band), dtype=np.float64)
        grid = np.stack(np.meshgrid(cols, rows), axis=-1)  # (h, w, 2)
        pix = grid[:, :, None, :] + sub[None, None]
        o, d, ok = cache.water_rays(camera, pix.reshape(-1, 2), (r0, len(rows), ss))
        traced = trace_water_rays(camera, o, d, ok, surface, t)
        value = scene.shade(traced.origins, traced.directions, traced.valid)
        image[r0:r0 + len(rows)] = value.reshape(len(rows), width, ss * ss).mean(axis=-1)
    return image


def sensor_image(image: np.ndarray, settings: RenderSettings, rng: np.random.Generator | None) -> np.ndarray:
    """Additive Gaussian noise of ``settings.noise_sigma`` (drawn from ``rng``), then 8 bits: uint8 (H, W)."""
    if settings.noise_sigma > 0:
        rng = rng or np.random.default_rng()
        image = image + rng.normal(0.0, settings.noise_sigma, image.shape).astype(np.float32)
    return np.clip(np.rint(image * 255.0), 0, 255).astype(np.uint8)


def _render_interpolated(camera: RefractiveCamera, surface: HeightField, t: float, scene: Scene,
                         settings: RenderSettings, cache: RayCache) -> np.ndarray:
    ss, step = int(settings.supersample), int(settings.trace_step)
    width, height = camera.lens.width, camera.lens.height
    us = (np.arange(width * ss) + 0.5) / ss - 0.5
    vs = (np.arange(height * ss) + 0.5) / ss - 0.5
    samples = np.stack(np.meshgrid(us, vs), axis=-1)  # (Hs, Ws, 2), regular
    m = step * ss
    water = cache.water_rays_where(camera, samples.reshape(-1, 2), ('samples', ss))  # only where not interpolated
    lattice = cache.water_rays(camera, lattice_pixels(samples, m), ('lattice', ss, m))
    origins, dirs, valid = interpolated_rays(camera, surface, t, samples, m, water, lattice)
    value = scene.shade(origins, dirs, valid).reshape(height, ss, width, ss)
    return value.mean(axis=(1, 3))
