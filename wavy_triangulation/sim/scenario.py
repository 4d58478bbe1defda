"""Simulation scenarios: a YAML file describing rig, targets, waves and timing.

Layout (all lengths in metres, angles in degrees)::

    name: pool
    fps: 30
    frames: 30
    rig:
      cameras: 2               # along rig x, centred on the origin
      baseline: 0.275
      depth: 0.15              # camera centres below the mean water level
      tilt_deg: 0.0            # each camera tilted towards the rig centre
      focal_px: 500.0
      size: [640, 480]
      distortion: [-0.05, 0.01, 0.0, 0.0, 0.0]   # plumb_bob
      housing: {distances: [0.005, 0.008], indices: [1.0, 1.49, 1.333]}
      air_index: 1.0           # set to the water index for a scene under water (no interface)
      motion: {kind: buoy}     # optional: the rig moves (sim/rig_motion.py); absent: at rest
    waves:
      mode: spectral           # spectral | lab | flat
      wind_speed: 2.5
      peak_to_peak: 0.02
      seed: 1
      ripples: [[0.002, 0.08, 0.0, 0.0]]   # lab mode: amplitude, wavelength, direction (deg), phase
      ramp: {start_s: 0.0, duration_s: 20.0, factor: 4.0}   # optional (spectral, lab): the elevation times
                               # a(t) = 1 + (factor - 1) clip((t - start_s) / duration_s, 0, 1) (sim/wave_ramp.py)
    targets:
      - {center: [0.0, 0.0, 1.45], size: [1.2, 0.9], texture: grace_hopper.jpg}   # or 'checkerboard 10x8', 'noise 7'
      # optional rpy: [roll, pitch, yaw] (degrees): the board turned by Rz(yaw) Ry(pitch) Rx(roll)
      # from facing straight down (u axis along +x)
      # optional per-frame poses (cycled): [x, y, z, roll, pitch, yaw] in metres and degrees,
      # the board turned by Rz(yaw) Ry(pitch) Rx(roll) from facing straight down

Every field is validated when read; errors name the field.

Frames: the world (``odom``, gravity-aligned, +z up) is the rig frame at rest, the mean water
level its plane ``z = rig.depth``, the cameras at ``z = 0``. A moving rig (``rig.motion``) carries
its cameras: at time ``t`` a camera's world pose is ``R_world_rig R_rig_cam``,
``t_world_rig + R_world_rig t_rig_cam`` (:meth:`Scenario.cameras_at`) while the water surface and
the targets stay where they are in the world.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from .. import yaml_io
from ..errors import InputError, ParameterError, WavyError
from ..geometry import FlatInterface, FlatPortHousing, LensModel, RefractiveCamera
from .ray_tracer import FlatSurface, HeightField
from .rig_motion import RigMotion, motion_from_spec, rotation_rpy
from .scene import PlanarTarget, Scene, bundled_texture

SCENARIO_DIR = Path(__file__).resolve().parent / 'scenarios'
RIGHT_DELAY_NS = 3_000_000  # the right camera (of two) fires this long after the left


def camera_delays_ns(n: int) -> tuple[int, ...]:
    """Each of ``n`` cameras' trigger delay after the frame time (ns): 3 ms for the right one of two."""
    return tuple(RIGHT_DELAY_NS if n == 2 and i == 1 else 0 for i in range(n))


@dataclass(frozen=True)
class Scenario:
    """A validated scenario: the raw mapping plus what it builds."""

    name: str
    fps: float
    frames: int
    cameras: tuple[RefractiveCamera, ...]
    surface: HeightField
    scene: Scene
    spec: Mapping[str, Any]
    poses: tuple[np.ndarray | None, ...] = ()
    motion: RigMotion = field(default_factory=RigMotion)

    def scene_at(self, frame: int) -> Scene:
        """The scene of frame ``frame``: targets with ``poses`` cycle through them."""
        if not any(p is not None for p in self.poses):
            return self.scene
        moved = [t if p is None else t.placed(p[frame % len(p)]) for t, p in zip(self.scene.targets, self.poses)]
        return Scene(moved, sky=self.scene.sky, dark_water=self.scene.dark_water)

    @property
    def mean_level(self) -> float:
        return self.cameras[0].interface.offset

    def frame_time(self, index: int) -> float:
        return index / self.fps

    def camera_times(self, frame: int) -> tuple[float, ...]:
        """Each camera's time (s) in frame ``frame``: the frame time plus its trigger delay."""
        return tuple(self.frame_time(frame) + d * 1e-9 for d in camera_delays_ns(len(self.cameras)))

    def cameras_at(self, t: float) -> tuple[RefractiveCamera, ...]:
        """The cameras in the world at time ``t``: the static ``cameras`` (same objects) at rest, else each
        placed by the rig's pose (module docstring); their interface is the world's water plane."""
        if not self.motion.moving:
            return self.cameras
        rot, trans = self.motion.pose(t)
        return tuple(placed(cam, rot, trans) for cam in self.cameras)

    def frame_cameras(self, frame: int) -> tuple[RefractiveCamera, ...]:
        """The cameras of frame ``frame``, each in the world at its own time (:meth:`camera_times`)."""
        if not self.motion.moving:
            return self.cameras
        rot, trans = self.motion.pose(np.array(self.camera_times(frame)))
        return tuple(placed(cam, r, t) for cam, r, t in zip(self.cameras, rot, trans))


def placed(camera: RefractiveCamera, R_world_rig: np.ndarray, t_world_rig: np.ndarray) -> RefractiveCamera:
    """``camera`` (posed in the rig) carried by a rig at ``R_world_rig``, ``t_world_rig``: posed in the world.
    Lens, housing and interface stay the same objects (the interface is the world's water plane)."""
    return dataclasses.replace(camera, R_rig_cam=R_world_rig @ camera.R_rig_cam,
                               t_rig_cam=t_world_rig + R_world_rig @ camera.t_rig_cam)


def held_still(scenario: Scenario) -> Scenario:
    """The same scenario (the same waves, targets, cameras and the rest of its spec) with the rig at rest."""
    rig = {k: v for k, v in (scenario.spec.get('rig', {}) or {}).items() if k != 'motion'}
    return dataclasses.replace(scenario, motion=RigMotion(), spec={**scenario.spec, 'rig': rig})


def sample_points(scenario: Scenario, per_side: int, frame: int = 0) -> np.ndarray:
    """A ``per_side`` x ``per_side`` grid on each target of frame ``frame`` (inner 80 %), (P, 3): per target
    ``center + 0.8 (a w u + b h v)`` for ``a``, ``b`` in ``(k + 0.5) / per_side - 0.5`` (``a`` the slower index)."""
    grid = (np.arange(per_side) + 0.5) / per_side - 0.5
    a, b = (g.reshape(-1, 1) for g in np.meshgrid(grid, grid, indexing='ij'))
    pts = [target.center + 0.8 * (a * target.size[0] * target.u_axis + b * target.size[1] * target.v_axis)
           for target in scenario.scene_at(frame).targets]
    return np.concatenate(pts) if pts else np.empty((0, 3))


def _number(spec: Mapping[str, Any], key: str, where: str, default: float | None = None) -> float:
    value = spec.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
        raise InputError(f'scenario {where}.{key} must be a finite number, got {value!r}')
    return float(value)


def _vector(spec: Mapping[str, Any], key: str, where: str, length: int, default: list | None = None) -> np.ndarray:
    value = spec.get(key, default)
    arr = np.asarray(value, dtype=float) if isinstance(value, (list, tuple)) else None
    if arr is None or arr.shape != (length,) or not np.isfinite(arr).all():
        raise InputError(f'scenario {where}.{key} must be a list of {length} numbers, got {value!r}')
    return arr


def _cameras(rig: Mapping[str, Any]) -> tuple[RefractiveCamera, ...]:
    n = int(_number(rig, 'cameras', 'rig', 2))
    if n < 1:
        raise InputError(f'scenario rig.cameras must be >= 1, got {n}')
    baseline = _number(rig, 'baseline', 'rig', 0.275)
    depth = _number(rig, 'depth', 'rig', 0.15)
    if depth <= 0:
        raise InputError(f'scenario rig.depth must be > 0, got {depth}')
    tilt = np.radians(_number(rig, 'tilt_deg', 'rig', 0.0))
    f = _number(rig, 'focal_px', 'rig', 500.0)
    width, height = (int(v) for v in _vector(rig, 'size', 'rig', 2, [640, 480]))
    dist = np.asarray(rig.get('distortion', []), dtype=float)
    lens = LensModel(K=np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]]), D=dist,
                     model='plumb_bob', width=width, height=height)
    hs = rig.get('housing', {}) or {}
    housing = FlatPortHousing(normal=_vector(hs, 'normal', 'rig.housing', 3, [0.0, 0.0, 1.0]),
                              distances=tuple(hs.get('distances', (0.005, 0.008))),
                              indices=tuple(hs.get('indices', (1.0, 1.49, 1.333))))
    # air_index = the water's index removes the interface: a board under water seen through the ports
    air_index = _number(rig, 'air_index', 'rig', 1.0)
    interface = FlatInterface.water_surface(height=depth, mu_water=housing.outer_index, mu_air=air_index)
    xs = (np.arange(n) - (n - 1) / 2.0) * (baseline / max(n - 1, 1) if n > 1 else 0.0)
    cams = []
    for x in xs:
        a = -np.sign(x) * tilt  # towards the rig centre, about the rig y axis
        rot = np.array([[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]])
        cams.append(RefractiveCamera(lens=lens, housing=housing, R_rig_cam=rot, t_rig_cam=np.array([x, 0.0, 0.0]),
                                     interface=interface))
    return tuple(cams)


def _surface(waves: Mapping[str, Any]) -> HeightField:
    """The scenario's water surface: its waves (:func:`_waves`), ramped in time by ``waves.ramp`` if given
    (``wave_ramp``: ``eta_r = a(t) eta``); without a ramp, the very surface of the waves."""
    if not isinstance(waves, Mapping) or 'ramp' not in waves:
        return _waves(waves)
    from .wave_ramp import RampedSurface, ramp_from_spec

    ramp = ramp_from_spec(waves['ramp'])
    base = _waves({k: v for k, v in waves.items() if k != 'ramp'})
    if isinstance(base, FlatSurface):
        raise InputError('scenario waves.ramp needs waves to ramp: mode flat has none (drop the ramp)')
    return RampedSurface(base, ramp)


def _waves(waves: Mapping[str, Any]) -> HeightField:
    mode = waves.get('mode', 'spectral')
    if mode == 'flat':
        return FlatSurface()
    from .wave_surface import WaveParameters, WaveSurface

    if mode == 'lab':
        ripples = waves.get('ripples')
        if not isinstance(ripples, list) or not ripples:
            raise InputError('scenario waves.ripples must be a non-empty list for mode: lab')
        return WaveSurface.lab(ripples=[(float(a), float(w), np.radians(float(d)), float(p))
                                        for a, w, d, p in ripples])
    if mode != 'spectral':
        raise InputError(f"scenario waves.mode must be 'spectral', 'lab' or 'flat', got {mode!r}")
    keys = ('wind_speed', 'peak_to_peak', 'seed', 'domain', 'grid', 'capillary', 'capillary_gain', 'spreading',
            'wind_direction')
    unknown = sorted(set(waves) - set(keys) - {'mode'})
    if unknown:
        raise InputError(f'scenario waves has unknown keys {unknown} (known: mode, {", ".join(keys)}, ramp)')
    params = {k: waves[k] for k in keys if k in waves}
    if 'wind_direction' in params:  # degrees in the file, like every other scenario angle
        params['wind_direction'] = np.radians(float(params['wind_direction']))
    return WaveSurface.from_parameters(WaveParameters(**params))


def _poses(item: Mapping[str, Any], where: str) -> np.ndarray | None:
    poses = item.get('poses')
    if poses is None:
        return None
    arr = np.asarray(poses, dtype=float) if isinstance(poses, list) else None
    if arr is None or arr.ndim != 2 or arr.shape[1] != 6 or not len(arr) or not np.isfinite(arr).all():
        raise InputError(f'scenario {where}.poses must be a list of [x, y, z, roll, pitch, yaw] '
                         f'(metres, degrees), got {poses!r}')
    return arr


def _targets(items: Any) -> Scene:
    if not isinstance(items, list) or not items:
        raise InputError('scenario targets must be a non-empty list')
    targets = []
    for i, item in enumerate(items):
        where = f'targets[{i}]'
        texture = str(item.get('texture', 'grace_hopper.jpg'))
        if texture.startswith('checkerboard'):
            image = checkerboard_texture(texture, where)
        elif texture.startswith('noise'):
            image = noise_texture(texture, where)
        else:
            image = bundled_texture(texture)
        target = PlanarTarget(center=_vector(item, 'center', where, 3), size=tuple(_vector(item, 'size', where, 2)),
                              texture=image)
        if item.get('rpy') is not None:
            target = target.placed(np.concatenate([target.center, _vector(item, 'rpy', where, 3)]))
        targets.append(target)
    return Scene(targets)


def checkerboard_texture(spec: str, where: str = 'texture', square_px: int = 32) -> np.ndarray:
    """``'checkerboard COLSxROWS'`` (squares) -> a grey board texture (dark 0.1 / light 0.9)."""
    try:
        cols, rows = (int(v) for v in spec.split()[1].lower().split('x'))
    except (IndexError, ValueError):
        raise InputError(f"scenario {where}.texture: expected 'checkerboard COLSxROWS', got {spec!r}") from None
    if cols < 2 or rows < 2:
        raise InputError(f'scenario {where}.texture: a checkerboard needs at least 2x2 squares, got {spec!r}')
    board = np.add.outer(np.arange(rows * square_px) // square_px, np.arange(cols * square_px) // square_px) % 2
    return (0.1 + 0.8 * board).astype(np.float32)


def noise_texture(spec: str, where: str = 'texture', size_px: int = 512) -> np.ndarray:
    """``'noise SEED'`` -> a (size_px, size_px) grey texture in [0.05, 0.95]: seeded pink noise.

    White noise filtered to an amplitude spectrum ``f^-1.25`` (a little more contrast in the
    coarse octaves, like natural surfaces) between 2 cycles per texture and a wavelength of 6
    texels, scaled to mean 0.5 and standard deviation 0.2. Every seed is a different pattern, so boards
    textured with different seeds never repeat each other's features (a repeated photo makes
    every descriptor ambiguous to the ratio test of the stereo matcher)."""
    try:
        _, seed_text = spec.split()
        seed = int(seed_text)
    except ValueError:
        raise InputError(f"scenario {where}.texture: expected 'noise SEED' (an integer >= 0), got {spec!r}") from None
    if seed < 0:
        raise InputError(f'scenario {where}.texture: the noise seed must be >= 0, got {spec!r}')
    f = np.hypot(*np.meshgrid(np.fft.fftfreq(size_px), np.fft.fftfreq(size_px), indexing='ij'))  # cycles/texel
    band = (f >= 2.0 / size_px) & (f <= 1.0 / 6.0)
    gain = np.where(band, np.where(f > 0, f, 1.0) ** -1.25, 0.0)
    white = np.random.default_rng(seed).standard_normal((size_px, size_px))
    field = np.fft.ifft2(np.fft.fft2(white) * gain).real
    field = 0.5 + 0.2 * (field - field.mean()) / field.std()
    return np.clip(field, 0.05, 0.95).astype(np.float32)


def scaled(scenario: Scenario, factor: float) -> Scenario:
    """The same scenario seen by cameras of ``factor`` x the image size and focal length.

    Same field of view, rig, waves and targets; pixels (and the distortion in px) scale by
    ``factor``, so a 640x480 scenario renders at 320x240 with ``factor = 0.5`` about four
    times faster. The scaled spec is the returned scenario's ``spec`` (what a bag's sidecar
    records), with the scenario's current frame count. The scaled size must be whole pixels,
    at least 16 each way."""
    if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not (np.isfinite(factor) and factor > 0):
        raise ParameterError(f'scale factor must be a positive finite number, got {factor!r}')
    rig = dict(scenario.spec.get('rig', {}) or {})
    size = _vector(rig, 'size', 'rig', 2, [640, 480]) * factor
    if not np.allclose(size, np.round(size), rtol=0.0, atol=1e-9) or size.min() < 16:
        raise ParameterError(f'scale factor {factor:g} gives an image of {size[0]:g}x{size[1]:g} px: '
                             'it must be whole pixels, at least 16 each way')
    rig['size'] = [int(round(v)) for v in size]
    rig['focal_px'] = _number(rig, 'focal_px', 'rig', 500.0) * factor
    spec = {**scenario.spec, 'rig': rig, 'frames': scenario.frames}
    return scenario_from_spec(spec, default_name=scenario.name)


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A scenario by file path, or by name from the bundled ``sim/scenarios/NAME.yaml``."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f'{name_or_path}.yaml'
    if not path.is_file():
        known = sorted(p.stem for p in SCENARIO_DIR.glob('*.yaml'))
        raise InputError(f'scenario not found: {name_or_path} (known: {", ".join(known)})')
    try:
        spec = yaml_io.read_checked(path)  # no aliases, no huge lists: nothing expands
    except OSError as exc:
        raise InputError(f'{path}: cannot be read ({exc.strerror or exc})') from None
    except yaml.YAMLError as exc:
        raise InputError(f'{path}: not valid YAML ({yaml_io.yaml_problem(exc)})') from None
    try:
        return scenario_from_spec(spec, default_name=path.stem)
    except WavyError as exc:  # a value of the file: an InputError, or a GeometryError of its rig
        raise type(exc)(f'{path}: {exc}') from None


def scenario_from_spec(spec: object, *, default_name: str = 'scenario') -> Scenario:
    """A scenario from its parsed YAML mapping (also the ``scenario`` entry of a bag's ground-truth sidecar)."""
    if not isinstance(spec, Mapping):
        raise InputError('a scenario must be a mapping')
    fps = _number(spec, 'fps', 'scenario', 30.0)
    frames = int(_number(spec, 'frames', 'scenario', 30))
    if fps <= 0 or frames < 1:
        raise InputError(f'scenario fps must be > 0 and frames >= 1, got {fps}, {frames}')
    rig = spec.get('rig', {}) or {}
    cameras = _cameras(rig)
    motion = motion_from_spec(rig.get('motion') if isinstance(rig, Mapping) else None)
    _check_submerged(cameras, motion)
    return Scenario(name=str(spec.get('name', default_name)), fps=fps, frames=frames,
                    cameras=cameras, surface=_surface(spec.get('waves', {}) or {}),
                    scene=_targets(spec.get('targets')), spec=spec,
                    poses=tuple(_poses(t, f'targets[{i}]') for i, t in enumerate(spec.get('targets'))),
                    motion=motion)


def port_heights(cameras: tuple[RefractiveCamera, ...], motion: RigMotion, t: np.ndarray) -> np.ndarray:
    """World z (T, V) of the highest point of each camera's port at times ``t`` (:func:`_port_tops`)."""
    rot, trans = motion.pose(np.asarray(t, dtype=np.float64))  # (T, 3, 3), (T, 3)
    return _port_tops(cameras, rot, trans[..., 2])


_PORT_RADIUS_M = 0.02


def _port_tops(cameras: tuple[RefractiveCamera, ...], rot: np.ndarray, heave: np.ndarray) -> np.ndarray:
    """World z (T, V) of the top of each camera's port (its outer surface, taken as a disc of 2 cm
    radius around the axis) for rig attitudes ``rot`` (T, 3, 3) and rig heights ``heave`` (T,)."""
    out = []
    for cam in cameras:
        axis = rot @ (cam.R_rig_cam @ cam.housing.normal)  # (T, 3)
        centre = heave + (rot @ cam.t_rig_cam)[..., 2] + cam.housing.total_thickness * axis[..., 2]
        out.append(centre + _PORT_RADIUS_M * np.sqrt(np.maximum(1.0 - axis[..., 2] ** 2, 0.0)))  # the rim's rise
    return np.stack(out, axis=-1)


def _check_submerged(cameras: tuple[RefractiveCamera, ...], motion: RigMotion) -> None:
    """A moving rig's ports must stay under the mean water level at every combination of its heave,
    roll and pitch within their amplitudes (they all meet sooner or later; yaw and drift change no
    height), so the check holds however many frames are rendered."""
    if not motion.moving:
        return
    span = np.linspace(-1.0, 1.0, 9)
    h, r, p = (g.reshape(-1) for g in np.meshgrid(span * motion.heave_m, span * np.radians(motion.roll_deg),
                                                  span * np.radians(motion.pitch_deg), indexing='ij'))
    top = _port_tops(cameras, rotation_rpy(np.stack([r, p, np.zeros_like(r)], axis=-1)), h)
    level = cameras[0].interface.offset
    if top.max() >= level:
        i, v = np.unravel_index(int(np.argmax(top)), top.shape)
        raise InputError(f'scenario rig.motion can lift camera {v}\'s port to z = {top[i, v]:.4f} m (heave '
                         f'{h[i]:+.3f} m, roll {np.degrees(r[i]):+.1f} deg, pitch {np.degrees(p[i]):+.1f} deg), '
                         f'above the mean water level {level:g} m (rig.depth): less heave, roll or pitch')
