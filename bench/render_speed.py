"""Rendering speed of the ray-traced wavy-water simulator.

A 640x480 stereo pair of the ``pool`` scenario (spectral waves, two textured
targets), 2x2 supersampling, after the first frame (lens and port are traced
once per camera and cached, as ``simulate`` does). Also the exact-tracer
throughput in rays/s. Target: a stereo pair in <= 1 s.

Run: python bench/render_speed.py
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import best_time, emit  # noqa: E402

from wavy_triangulation.sim.renderer import RayCache, RenderSettings, render  # noqa: E402
from wavy_triangulation.sim.scenario import load_scenario  # noqa: E402


def main() -> None:
    sc = load_scenario('pool')
    settings = RenderSettings(supersample=2)
    caches = [RayCache() for _ in sc.cameras]
    frame = [0]

    def pair() -> None:
        t = sc.frame_time(frame[0])
        for cam, cache in zip(sc.cameras, caches):
            render(cam, sc.surface, t, sc.scene, settings, None, cache)
        frame[0] += 1

    first = best_time(pair, repeats=1)
    steady = best_time(pair, repeats=3)
    w, h = sc.cameras[0].lens.width, sc.cameras[0].lens.height
    rays = 2 * w * h * settings.supersample ** 2
    metrics = {'stereo_pair_s': steady, 'first_pair_s': first, 'rays_per_s': rays / steady,
               'width': w, 'height': h, 'supersample': settings.supersample}
    for k, v in metrics.items():
        print(f'{k:20s} {v:.4g}')
    emit('render_speed', metrics, {'stereo_pair_s': (steady, '<=', 1.0)})


if __name__ == '__main__':
    main()
