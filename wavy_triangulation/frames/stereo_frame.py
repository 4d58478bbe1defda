"""One paired multi-camera frame, as the pipeline takes it (no ROS)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry import LensModel


@dataclass
class StereoFrame:
    """One paired frame: stamps and grey images per camera (rig order), current lenses and water height."""

    stamps_ns: list[int]
    images: list[np.ndarray | None]
    lenses: dict[str, LensModel]
    surface_height: float | None
    problems: list[str] = field(default_factory=list)
    lens_problems: dict[str, str] = field(default_factory=dict)  # camera -> why its CameraInfo was refused

    @property
    def stamp_ns(self) -> int:
        return self.stamps_ns[0]
