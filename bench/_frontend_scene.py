"""Shared by the front-end benchmarks: rendered pool frames with their truth, cached on disk."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from wavy_triangulation.progress import ProgressBar
from wavy_triangulation.sim.renderer import RayCache, RenderSettings, render
from wavy_triangulation.sim.scenario import Scenario, load_scenario

CACHE = Path(__file__).resolve().parent / 'out' / 'cache'


def pool_frames(frames: int, *, scenario: str = 'pool', seed: int = 0) -> tuple[Scenario, np.ndarray]:
    """The scenario and its rendered grey frames (F, V, H, W) uint8 (sensor noise 1 %, 2x2 supersampling)."""
    sc = load_scenario(scenario)
    path = CACHE / f'{scenario}_{frames}_{seed}.npz'
    if path.is_file():
        return sc, np.load(path)['images']
    rng = np.random.default_rng(seed)
    caches = [RayCache() for _ in sc.cameras]
    out = []
    with ProgressBar(frames, f'render {scenario}') as bar:
        for f in range(frames):
            t = sc.frame_time(f)
            out.append([render(cam, sc.surface, t, sc.scene_at(f), RenderSettings(), rng, c)
                        for cam, c in zip(sc.cameras, caches)])
            bar.update()
    images = np.array(out)
    CACHE.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, images=images)
    return sc, images
