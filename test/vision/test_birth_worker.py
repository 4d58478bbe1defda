"""The birth matcher's worker process: the same matches as in process, failures as exceptions."""
from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import numpy as np
import pytest

from wavy_triangulation.bag.stereo_frames import stereo_frames
from wavy_triangulation.estimation.distortion_model import DistortionModel
from wavy_triangulation.settings.settings import load_settings
from wavy_triangulation.vision import birth_worker
from wavy_triangulation.vision.front_end import FrontEnd, FrontEndParams

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope='module')
def pool() -> tuple[list, list]:
    rig = load_settings(REPO / 'config' / 'pool_rig.yaml').rig
    frames = [f for f in stereo_frames(REPO / 'bags' / 'pool', rig) if len(f.lenses) == 2][:4]
    cams = rig.build_cameras(frames[0].lenses, surface_height=frames[0].surface_height)
    return [cams['left'], cams['right']], frames


def test_worker_matches_equal_in_process_matches(pool: tuple[list, list]) -> None:
    cams, frames = pool
    fe = FrontEnd(cams, [DistortionModel(covariance=np.diag([9.0, 6.0]))] * 2)
    left, right = frames[0].images
    mask = np.full(left.shape, 255, np.uint8)
    mask[:, :320] = 0
    here = fe.matcher.match(left, right, left_mask=mask)
    there = birth_worker.submit(fe.matcher, left, right, mask, None).result(timeout=60)
    assert len(here) > 50 and (here.left[:, 0] >= 320 - 16).all()
    for name in ('left', 'right', 'points', 'chi2'):
        np.testing.assert_array_equal(getattr(there, name), getattr(here, name))
    fe.close()


def test_a_dead_worker_fails_the_job_and_a_new_one_starts(pool: tuple[list, list]) -> None:
    cams, frames = pool
    fe = FrontEnd(cams, [DistortionModel(covariance=np.diag([9.0, 6.0]))] * 2)
    birth_worker.warm_up()
    birth_worker._get()._proc.kill()
    birth_worker._get()._proc.wait()
    # the old worker is gone: the next job goes to a fresh process and succeeds
    out = birth_worker.submit(fe.matcher, *frames[0].images).result(timeout=60)
    assert len(out) > 50
    # any picklable object with a .match: re's raises TypeError on these arguments, in the worker
    job = birth_worker.submit(re.compile('x'), *frames[0].images)  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        job.result(timeout=60)
    fe.close()


def test_front_end_adopts_births_from_the_worker(pool: tuple[list, list]) -> None:
    import time
    from concurrent.futures import wait

    cams, frames = pool
    params = dataclasses.replace(FrontEndParams(spawn_every=2), async_births=True, birth_worker='process')
    with FrontEnd(cams, [DistortionModel(covariance=np.diag([9.0, 6.0]))] * 2, params) as fe:
        born = 0
        for k in range(12):
            born += len(fe.process(frames[min(k, 3)].images).born)
            time.sleep(0.2)  # a few frame periods ...
            if fe._births is not None:  # ... and the worker's match, however loaded the machine
                wait([fe._births[0]], timeout=60)
        assert born > 50
