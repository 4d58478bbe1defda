"""How far can re-association take a scene? The error with every birth continued by truth (issue 15).

A diagnostic, not a product path: it bounds what any re-association of births can reach with
today's tracking, so a target it misses needs more measurements per landmark, not a better
association. The scene's bag (``_long_scenes``, cached) is replayed twice in this process through
``Pipeline`` with the parameter file of ``long_horizon`` (the scene's own Sigma_x and lag-1):

* ``pipeline``: as shipped;
* ``oracle``: a ``Pipeline`` whose births are first given, by truth, to the landmark they see: a
  born track whose left pixel sees a scene point within ``--tolerance`` (default 1 %) of the range
  from a landmark's birth truth continues that landmark (nearest first, one birth per landmark,
  live landmarks excluded); the other births go through the shipped path (withdrawal, new
  landmark). Nothing else changes: tracking, re-detection, estimation and boxes are the shipped ones.

Per run, at frames 16, 100, ``--frames`` / 2 and ``--frames``: the median relative error of the
published landmarks against their birth truth (as ``long_horizon`` scores it), their median
``n_frames`` and the box coverage; and the fraction of frames each landmark was measured in.

Run: python bench/association_bound.py [--scene rough] [--frames 300] [--tolerance 0.01]
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _crlb import measured_statistics  # noqa: E402
from _long_scenes import scene_bag  # noqa: E402
from _report import emit  # noqa: E402
from long_horizon import parameter_file  # noqa: E402

from wavy_triangulation.bag.stereo_frames import stereo_frames  # noqa: E402
from wavy_triangulation.pipeline import Pipeline  # noqa: E402
from wavy_triangulation.progress import ProgressBar  # noqa: E402
from wavy_triangulation.report.ground_truth import left_view_points  # noqa: E402
from wavy_triangulation.report.truth_file import GroundTruth, load_truth  # noqa: E402
from wavy_triangulation.settings.settings import load_settings  # noqa: E402


class OraclePipeline(Pipeline):
    """``Pipeline`` whose births continue the landmark their truth point belongs to (module docstring)."""

    def __init__(self, *args: object, truth: GroundTruth, birth: dict[int, np.ndarray], tolerance: float,
                 **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.truth, self.birth, self.tolerance = truth, birth, tolerance
        self.continued = 0

    def _adopt_births(self, born, out_ids, pixels, templates, stamp, counts, fields):  # type: ignore[no-untyped-def]
        fe, acc = self.front_end, self.accumulator
        if len(born) and fe is not None and acc is not None:
            rows = np.flatnonzero(np.isin(out_ids, born))
            seen = left_view_points(self.truth, stamp, pixels[rows, 0])
            live = set(self.landmarks.of_tracks(fe.ids[~np.isin(fe.ids, born)]).tolist()) if len(fe.ids) else set()
            cands = [int(i) for i in self.landmarks.ids
                     if int(i) in self.birth and np.isfinite(self.birth[int(i)]).all() and int(i) not in live
                     and acc.known([int(i)]).all()]
            if cands:
                where = np.array([self.birth[i] for i in cands])
                tracks, marks = [], []
                for j, r in enumerate(rows):
                    if not np.isfinite(seen[j]).all():
                        continue
                    d = np.linalg.norm(where - seen[j], axis=1)
                    d[np.isin(cands, marks)] = np.inf
                    o = int(np.argmin(d))
                    if d[o] < self.tolerance * np.linalg.norm(seen[j]):
                        tracks.append(int(out_ids[r]))
                        marks.append(cands[o])
                if tracks:
                    self.landmarks.attach(np.array(tracks), np.array(marks))
                    acc.revive(marks)
                    self.continued += len(tracks)
                    born = born[~np.isin(born, tracks)]
        super()._adopt_births(born, out_ids, pixels, templates, stamp, counts, fields)


def run(bag: Path, params: Path, truth: GroundTruth, frames: int, *, oracle: bool, tolerance: float,
        marks: list[int]) -> dict[str, float]:
    """One replay of ``frames`` frames; the numbers at ``marks`` (module docstring)."""
    st = load_settings(params)
    birth: dict[int, np.ndarray] = {}
    measured: dict[int, int] = {}
    out: dict[str, float] = {}
    pipe = OraclePipeline(st.rig, st.pipeline, truth=truth, birth=birth, tolerance=tolerance) if oracle \
        else Pipeline(st.rig, st.pipeline)
    with pipe, ProgressBar(frames, 'oracle' if oracle else 'pipeline') as bar:
        for k, frame in enumerate(stereo_frames(bag, st.rig, pressure_topic=st.pressure_topic), start=1):
            if k > frames:
                break
            est = pipe.process(frame)
            tid = np.asarray(est.track_ids, dtype=np.int64)
            new = np.array([int(i) not in birth for i in tid], dtype=bool)
            if new.any():
                for i, p in zip(tid[new], left_view_points(truth, est.stamp_ns, est.track_pixels[new, 0])):
                    birth[int(i)] = p
            for i in tid.tolist():
                measured[i] = measured.get(i, 0) + 1
            bar.update()
            if k in marks and len(est):
                true = np.array([birth.get(int(i), np.full(3, np.nan)) for i in est.ids])
                known = np.isfinite(true).all(axis=1)
                rel = np.linalg.norm(est.points[known] - true[known], axis=1) / np.linalg.norm(true[known], axis=1)
                inside = ((true[known] >= est.box_min[known]) & (true[known] <= est.box_max[known])).all(axis=1)
                out[f'err{k}'] = float(np.median(rel))
                out[f'median_frames{k}'] = float(np.median(est.n_frames))
                out[f'coverage{k}'] = float(inside.mean())
                out[f'published{k}'] = float(len(est))
    out['measured_fraction_median'] = float(np.median([n / frames for n in measured.values() if n >= 3]))
    if oracle:
        out['births_continued'] = float(pipe.continued)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--scene', default='rough', choices=('paper', 'rough', 'lab_tank'))
    parser.add_argument('--frames', type=int, default=300)
    parser.add_argument('--tolerance', type=float, default=0.01, help='of the range: a birth is its landmark')
    parser.add_argument('--workers', type=int, default=2, help='processes rendering a missing bag')
    args = parser.parse_args()
    full = {'paper': 600, 'rough': 600, 'lab_tank': 300}[args.scene]
    bag = scene_bag(args.scene, max(full, args.frames), workers=args.workers)
    raw = json.loads((bag / 'ground_truth.json').read_text())
    truth = load_truth(bag / 'ground_truth.json')
    sigma, rho = measured_statistics(raw)
    params = parameter_file(args.scene, raw, sigma, rho, 1.0)
    marks = sorted({16, 100, args.frames // 2, args.frames})
    metrics: dict[str, float] = {}
    for oracle in (False, True):
        got = run(bag, params, truth, args.frames, oracle=oracle, tolerance=args.tolerance, marks=marks)
        metrics.update({f'{args.scene}_{"oracle" if oracle else "pipeline"}_{k}': v for k, v in got.items()})
    for key, value in metrics.items():
        print(f'{key}: {value:.4g}')
    emit('association_bound', metrics, {})


if __name__ == '__main__':
    main()
