"""Ray-traced images of an airborne scene seen from under a wavy surface.

Every pixel is split into ``supersample^2`` sub-pixel rays (box-filter
antialiasing), each traced through lens, port, water and the wavy surface
(``ray_tracer.trace_camera``) into the scene (``scene.Scene``). Sensor noise is
additive Gaussian before 8-bit quantisation. Work is done in bands of rows so
memory stays bounded for large images.
"""
from __future__ import annotations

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


class RayCache:
    """The static part of every sub-pixel ray (lens and port), kept across frames of one camera.

    ``key`` names a set of pixels. The first camera asked about a key has its rays cached as
    :meth:`RefractiveCamera.water_rays` gives them, and that same camera object gets them back
    (a rig at rest: the very computation of an uncached call, bit for bit). A moving rig brings
    a new camera object every frame, the same lens and housing in a new pose: the port rays are
    then kept in the camera frame (computed once per lens and housing) and only carried into
    each frame's pose, exactly as ``water_rays`` does it. Cached objects are held, so an id
    is never taken for a camera that was freed."""

    def __init__(self) -> None:
        self._bands: dict[tuple, tuple[RefractiveCamera, tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}
        self._port: dict[tuple, tuple[object, object, tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}

    def water_rays(self, camera: RefractiveCamera, pixels: np.ndarray, key: tuple
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        held = self._bands.get(key)
        if held is not None and held[0] is camera:
            return held[1]
        port = self._port.get(key)
        if port is None or port[0] is not camera.lens or port[1] is not camera.housing:
            if held is None:  # the first camera of this key
                rays = camera.water_rays(camera.lens.pixel_to_ray(pixels))
                self._bands[key] = (camera, rays)
                return rays
            port = (camera.lens, camera.housing, camera.housing.backproject(camera.lens.pixel_to_ray(pixels)))
            self._port[key] = port
        self._bands.pop(key, None)  # a moving camera: its world rays are new every frame
        o_cam, d_cam, ok = port[2]
        rot = camera.R_rig_cam
        return o_cam @ rot.T + camera.t_rig_cam, d_cam @ rot.T, ok  # RefractiveCamera.water_rays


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
    water = cache.water_rays(camera, samples.reshape(-1, 2), ('samples', ss))
    lattice = cache.water_rays(camera, lattice_pixels(samples, m), ('lattice', ss, m))
    origins, dirs, valid = interpolated_rays(camera, surface, t, samples, m, water, lattice)
    value = scene.shade(origins, dirs, valid).reshape(height, ss, width, ss)
    return value.mean(axis=(1, 3))
