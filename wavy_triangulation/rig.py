"""The rig's geometry: cameras (pose, housing, distortion), the water, and the refractive cameras
built from them.

The values come from a ROS 2 parameter file, validated by the settings module
(:func:`wavy_triangulation.settings.settings.load_settings`; every parameter, its range and
default: :mod:`wavy_triangulation.settings.table`). The layout under ``<node>.ros__parameters``::

    frame_id: rig                 # the gravity-aligned rig frame (+z to the zenith)
    water.index: 1.333            # refractive index of the water
    water.surface_height: 0.15    # z of the flat WAI in the rig frame (m)
    water.density, water.atmospheric_pressure, water.pressure_sensor_z  # FluidPressure -> depth
    cameras: [left, right]
    left.camera_info_topic: /stereo/left/camera_info
    left.image_topic: /stereo/left/image_raw
    left.position: [x, y, z]      # camera centre in the rig frame (m)
    left.rpy: [roll, pitch, yaw]  # R_rig_cam = Rz(yaw) Ry(pitch) Rx(roll); 0 = looking straight up,
                                  # image right = rig +x, image down = rig +y
    left.housing.normal: [0, 0, 1]            # port normal in the camera optical frame
    left.housing.distances: [0.005, 0.008]    # d0 (centre to port), layer thicknesses (m)
    left.housing.indices: [1.0, 1.49, 1.333]  # mu_0 (inside) ... water
    left.distortion.covariance: [9.0, 0.0, 0.0, 9.0]  # Sigma_x (px^2, row-major 2x2), from learn-distortion
    distortion.kind: mixture      # 'gaussian' (eq. 13) or 'mixture' (eq. 40)
    distortion.alpha, distortion.tail_scale  # the mixture's core weight and tail sigma / core sigma
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .errors import InputError
from .estimation.distortion_model import DistortionModel
from .geometry import FlatInterface, FlatPortHousing, LensModel, RefractiveCamera
from .geometry.rotations import rotation_from_rpy

if TYPE_CHECKING:  # frames imports this module
    from .frames.pose_buffer import RigPose

GRAVITY = 9.80665


@dataclass(frozen=True)
class CameraConfig:
    """One camera of the rig, as read from the parameter file (``distortion``: its Sigma_x and the model)."""

    name: str
    camera_info_topic: str
    image_topic: str
    position: np.ndarray
    rpy: np.ndarray
    housing: FlatPortHousing
    distortion: DistortionModel
    # the variance's ratio to Sigma_x over the image, SHAPE_CELLS row by row from the top left (): the same everywhere)
    distortion_shape: tuple[float, ...] = ()

    @property
    def R_rig_cam(self) -> np.ndarray:
        return rotation_from_rpy(self.rpy)


@dataclass(frozen=True)
class WaterConfig:
    """The water body: indices, flat-surface height and pressure-to-depth constants."""

    index: float
    air_index: float
    surface_height: float
    density: float
    atmospheric_pressure: float
    pressure_sensor_z: float

    def surface_height_from_pressure(self, pressure_pa: float) -> float:
        """WAI height in the rig frame from an absolute pressure reading (Pa): the sensor's z plus its depth
        ``(p - p_atm) / (rho g)``; :class:`~wavy_triangulation.errors.InputError` for a reading that is
        not a positive number or not under water."""
        if not np.isfinite(pressure_pa) or pressure_pa <= 0.0:
            raise InputError(f'FluidPressure: pressure must be a positive number of Pa, got {pressure_pa}')
        depth = (pressure_pa - self.atmospheric_pressure) / (self.density * GRAVITY)
        if depth <= 0.0:
            raise InputError(f'FluidPressure: {pressure_pa} Pa is at or above the atmospheric pressure '
                             f'{self.atmospheric_pressure} Pa: the sensor is not under water')
        return self.pressure_sensor_z + depth

    def interface(self, surface_height: float | None = None) -> FlatInterface:
        height = self.surface_height if surface_height is None else surface_height
        return FlatInterface.water_surface(height=height, mu_water=self.index, mu_air=self.air_index)


@dataclass(frozen=True)
class RigConfig:
    """All cameras plus the water."""

    frame_id: str
    water: WaterConfig
    cameras: tuple[CameraConfig, ...]

    def build_cameras(
        self, lenses: Mapping[str, LensModel], *, surface_height: float | None = None,
    ) -> dict[str, RefractiveCamera]:
        """One :class:`RefractiveCamera` per configured camera, from its lens (CameraInfo)."""
        interface = self.water.interface(surface_height)
        out = {}
        for cam in self.cameras:
            if cam.name not in lenses:
                raise ValueError(f'no CameraInfo for camera {cam.name!r} (topic {cam.camera_info_topic})')
            out[cam.name] = RefractiveCamera(
                lens=lenses[cam.name], housing=cam.housing, R_rig_cam=cam.R_rig_cam,
                t_rig_cam=cam.position, interface=interface)
        return out


def world_cameras(cameras: Sequence[RefractiveCamera], poses: Sequence['RigPose'], *, surface_height: float,
                  water: WaterConfig) -> list[RefractiveCamera]:
    """The rig's cameras (rig frame) placed in the world frame by the rig's pose at each one's stamp.

    ``R_world_cam = R_world_rig R_rig_cam``, ``t_world_cam = t_world_rig + R_world_rig t_rig_cam``; the
    flat water surface is the horizontal world plane ``z = surface_height`` (docs/architecture.md,
    "Frames and units"), so in each camera it tilts with the rig. Only poses change: lens and housing are shared,
    nothing is rebuilt (~0.1 ms per camera). :class:`~wavy_triangulation.errors.GeometryError` if a
    camera would be above the surface."""
    if len(poses) != len(cameras):
        raise ValueError(f'world_cameras: {len(poses)} poses for {len(cameras)} cameras')
    interface = water.interface(surface_height)
    return [RefractiveCamera(lens=cam.lens, housing=cam.housing, R_rig_cam=pose.rotation @ cam.R_rig_cam,
                             t_rig_cam=pose.translation + pose.rotation @ cam.t_rig_cam, interface=interface)
            for cam, pose in zip(cameras, poses)]
