"""One paired multi-camera frame, as the pipeline takes it (no ROS)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry import LensModel
from .pose_buffer import RigPose


@dataclass
class StereoFrame:
    """One paired frame: stamps and grey images per camera (rig order), current lenses and water height.

    Without a pose source (``pose_required`` False) the rig is static: ``poses`` is None and
    ``surface_height`` is the water surface's z in the rig frame (None: the parameter's). With one,
    ``poses`` holds per camera (rig order) the rig body frame's pose in the world frame at that
    camera's own stamp, and ``surface_height`` is the surface's z in the world frame (None: the
    parameter's); ``poses`` None then means no pose could be had for this frame (``problems`` says
    why) and the frame brings no measurement."""

    stamps_ns: list[int]
    images: list[np.ndarray | None]
    lenses: dict[str, LensModel]
    surface_height: float | None
    problems: list[str] = field(default_factory=list)
    lens_problems: dict[str, str] = field(default_factory=dict)  # camera -> why its CameraInfo was refused
    poses: list[RigPose] | None = None  # per camera: the rig in the world at its stamp (a pose source)
    pose_required: bool = False         # a pose source is configured: no poses, no measurement

    @property
    def stamp_ns(self) -> int:
        return self.stamps_ns[0]
