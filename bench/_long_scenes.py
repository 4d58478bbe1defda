"""Long simulated scenes for the benchmarks, rendered on the fly and cached (never committed).

``scene_bag('paper', 600)`` renders the bundled scenario ``paper`` for 600 frames into
``bench/out/cache/paper_600_<hash>/`` (a rosbag2 MCAP directory with its ground-truth
sidecar) and returns that path; a later call with the same scene, frame count and size finds
the bag there and renders nothing. The hash is of the scenario spec as rendered (after
scaling and with the frame count), the render settings and the noise seed, so editing a
scenario renders it anew; a change of the simulator's code does not: delete
``bench/out/cache`` then. ``size`` (e.g. ``(320, 240)``) scales the image size and focal
length (``sim.scenario.scaled``) for quick runs. Frames are rendered in ``workers`` processes
(``sim.radiance_frames``; the bag is the same whatever the count), with a progress bar. 600
frames at 640x480 take about 7 minutes of one core.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
from pathlib import Path

from wavy_triangulation.errors import ParameterError
from wavy_triangulation.sim.renderer import RenderSettings
from wavy_triangulation.sim.scenario import Scenario, held_still, load_scenario, scaled, scenario_from_spec
from wavy_triangulation.sim.simulate import simulate_bag

REPO = Path(__file__).resolve().parents[1]
CACHE = REPO / 'bench' / 'out' / 'cache'
SETTINGS = RenderSettings()  # simulate's defaults: supersample 2, noise 0.01
SEED = 0


def parse_size(text: str) -> tuple[int, int]:
    """``'320x240'`` -> (320, 240)."""
    try:
        w, h = (int(v) for v in text.lower().split('x'))
    except ValueError:
        raise ParameterError(f"--size must be WIDTHxHEIGHT (e.g. 320x240), got {text!r}") from None
    return w, h


def long_scenario(name: str, frames: int, size: tuple[int, int] | None = None, *, still: bool = False,
                  wave_seed: int | None = None) -> Scenario:
    """The bundled scenario ``name`` with ``frames`` frames, scaled to ``size`` (width, height) if given;
    ``still``: its rig held still (``sim.scenario.held_still``: the same waves and targets); ``wave_seed``:
    another realisation of its sea (``waves.seed``; None: its own)."""
    if frames < 1:
        raise ParameterError(f'frames must be >= 1, got {frames}')
    sc = load_scenario(name)
    if wave_seed is not None:
        spec = copy.deepcopy(sc.spec)
        spec['waves']['seed'] = int(wave_seed)
        sc = scenario_from_spec(spec, default_name=name)
    sc = dataclasses.replace(sc, frames=frames)
    if still:
        sc = held_still(sc)
    width, height = sc.cameras[0].lens.width, sc.cameras[0].lens.height
    if size is None or tuple(size) == (width, height):
        return scaled(sc, 1.0)  # the spec then carries the frame count too
    factor = size[0] / width
    if abs(size[1] - factor * height) > 1e-9:
        raise ParameterError(f'size {size[0]}x{size[1]} does not keep the {name} scene\'s aspect ratio '
                             f'({width}x{height})')
    return scaled(sc, factor)


def cache_key(scenario: Scenario) -> str:
    """12 hex digits of the spec, render settings and seed the bag is rendered from."""
    blob = json.dumps({'spec': scenario.spec, 'render': dataclasses.asdict(SETTINGS), 'seed': SEED},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def _complete(path: Path, frames: int) -> bool:
    try:
        truth = json.loads((path / 'ground_truth.json').read_text())
    except (OSError, ValueError):
        return False
    return (path / 'metadata.yaml').is_file() and truth.get('frames') == frames


def scene_bag(name: str, frames: int, *, size: tuple[int, int] | None = None, workers: int = 2,
              show_progress: bool = True, still: bool = False, wave_seed: int | None = None) -> Path:
    """The cached bag of scene ``name`` over ``frames`` frames (module docstring), rendered if missing;
    ``still``: with its rig held still; ``wave_seed``: another realisation of its sea."""
    sc = long_scenario(name, frames, size, still=still, wave_seed=wave_seed)
    width, height = sc.cameras[0].lens.width, sc.cameras[0].lens.height
    seed = '' if wave_seed is None else f'_seed{wave_seed}'
    path = CACHE / f'{name}{"_still" if still else ""}{seed}_{frames}_{width}x{height}_{cache_key(sc)}'
    if _complete(path, frames):
        return path
    CACHE.mkdir(parents=True, exist_ok=True)
    bag, _ = simulate_bag(sc, path, settings=SETTINGS, seed=SEED, show_progress=show_progress, overwrite=True,
                          workers=workers)
    if not bag.complete or not _complete(path, frames):
        raise RuntimeError(f'rendering {name} stopped after {bag.frames} of {frames} frames ({bag.path})')
    return path
