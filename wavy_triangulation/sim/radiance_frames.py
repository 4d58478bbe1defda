"""The noiseless images of a scenario's frames, in frame order, rendered here or in worker processes.

Rendering (``renderer.render_radiance``) is deterministic and independent per frame, so the
frames of a long scenario can be split over processes; the caller draws the sensor noise
afterwards in frame order (``renderer.sensor_image``), so the bag is byte-identical whatever
the number of workers. Workers are started with ``spawn`` (no fork of a process that may run
threads), each gets the scenario once and keeps its own ray caches (for a moving rig the port
rays in the camera frame, carried into each frame's pose); at most ``2 x workers``
frames are in flight, so memory stays bounded however slow the consumer is.
"""
from __future__ import annotations

import multiprocessing
from collections import deque
from collections.abc import Iterator
from concurrent.futures import Future, ProcessPoolExecutor

import numpy as np

from ..errors import ParameterError
from .renderer import RayCache, RenderSettings, render_radiance
from .scenario import Scenario

_WORKER: dict[str, object] = {}  # the scenario, settings and ray caches of a worker process


def _render_frame(scenario: Scenario, settings: RenderSettings, caches: list[RayCache], frame: int
                  ) -> list[np.ndarray]:
    # the waves of the frame time; each camera where a moving rig has it at its own stamp
    t, scene = scenario.frame_time(frame), scenario.scene_at(frame)
    return [render_radiance(cam, scenario.surface, t, scene, settings, cache)
            for cam, cache in zip(scenario.frame_cameras(frame), caches)]


def _start_worker(scenario: Scenario, settings: RenderSettings) -> None:
    _WORKER.update(scenario=scenario, settings=settings, caches=[RayCache(scenario.motion.moving)
                                                                   for _ in scenario.cameras])


def _worker_frame(frame: int) -> list[np.ndarray]:
    return _render_frame(_WORKER['scenario'], _WORKER['settings'], _WORKER['caches'], frame)  # type: ignore[arg-type]


class RadianceFrames:
    """``for images in RadianceFrames(scenario, settings, workers=2): ...``: per frame 0 ..
    ``scenario.frames - 1`` the list (one per camera) of float32 (H, W) images in [0, 1].

    ``workers`` 1 renders in this process, frame by frame as they are asked for. Use as a
    context manager (or call :meth:`close`) so an early stop ends the workers."""

    def __init__(self, scenario: Scenario, settings: RenderSettings, *, workers: int = 1) -> None:
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
            raise ParameterError(f'workers must be an integer >= 1, got {workers!r}')
        self.scenario, self.settings, self.workers = scenario, settings, workers
        self._pool: ProcessPoolExecutor | None = None

    def __iter__(self) -> Iterator[list[np.ndarray]]:
        frames = range(self.scenario.frames)
        if self.workers == 1:
            caches = [RayCache(self.scenario.motion.moving) for _ in self.scenario.cameras]
            for f in frames:
                yield _render_frame(self.scenario, self.settings, caches, f)
            return
        self._pool = ProcessPoolExecutor(max_workers=self.workers, mp_context=multiprocessing.get_context('spawn'),
                                         initializer=_start_worker, initargs=(self.scenario, self.settings))
        in_flight: deque[Future[list[np.ndarray]]] = deque()
        todo = iter(frames)
        for f in todo:  # fill the window
            in_flight.append(self._pool.submit(_worker_frame, f))
            if len(in_flight) >= 2 * self.workers:
                break
        while in_flight:
            images = in_flight.popleft().result()
            nxt = next(todo, None)
            if nxt is not None:
                in_flight.append(self._pool.submit(_worker_frame, nxt))
            yield images
        self.close()

    def close(self) -> None:
        """End the workers (frames in flight are dropped)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> 'RadianceFrames':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
