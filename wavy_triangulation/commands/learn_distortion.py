"""Learn each camera's distortion covariance Sigma_x from a bag of a static scene.

The rig and the scene must hold still (paper §3.1, §7.1): points are tracked
in every view for the length of the bag, and the scatter of each track about
its mean is the refractive distortion. Sigma_x and the lag-1 are the pipeline's
own online estimator (estimation.online_distortion) run over those tracks with
no forgetting, the flat pixel being each track's mean (vision.distortion_learning
.learn_online): the Sigma_x of every camera is
written into a copy of the parameter file as <camera>.distortion.covariance
(px^2, row-major 2x2) and how it varies over the image as
<camera>.distortion.shape (the variance's ratio on a 4 x 3 grid,
estimation.distortion_shape), the lag-1 of the distortion's temporal
correlation (pooled over cameras, corrected for what each track's mean
absorbs) as distortion.lag1, clipped to its range [0, 0.99], and the
correlation between the first two cameras' distortions (image x, y) as
distortion.cross_view: the value replaced where the file has it, a line added
where it has none; everything else in the file (comments, layout) is kept as is.

example:
  wavy-triangulation learn-distortion bags/static --params config/pool_rig.yaml --output /tmp/pool_learned.yaml
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ..bag.stereo_frames import stereo_frames
from ..errors import InputError, OutputError, WavyError
from ..param_file_edit import set_parameters
from ..settings.settings import load_settings
from ..settings.table import BY_NAME
from ..vision.distortion_learning import describe_online, learn_distortion, learn_online, track_table
from ..vision.front_end import FrontEnd


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('bag', help='rosbag2 directory or .mcap file of a static scene')
    parser.add_argument('--params', required=True, help='ROS 2 parameter file describing the rig')
    parser.add_argument('--output', required=True, help='parameter file to write (the input plus Sigma_x)')
    parser.add_argument('--node', default=None, help='node name in the parameter file (default: the only one)')
    parser.add_argument('--min-frames', type=int, default=8, help='shortest track used (default %(default)s)')


def run(args: argparse.Namespace) -> int:
    settings = load_settings(args.params, node_name=args.node)
    rig, pairing = settings.rig, settings.pairing
    front: FrontEnd | None = None
    outputs = []
    reported = 0
    for frame in stereo_frames(args.bag, rig, slop_ns=pairing.slop_ns, queue_size=pairing.queue_size,
                               jump_ns=pairing.jump_ns, pressure_topic=settings.pressure_topic):
        for p in frame.problems:
            print(f'learn-distortion: {p}', file=sys.stderr)
        if front is None:
            missing = [c.name for c in rig.cameras if c.name not in frame.lenses]
            if missing:
                print(f'learn-distortion: frame at {frame.stamp_ns / 1e9:.3f} s skipped: no CameraInfo yet for '
                      f'{", ".join(missing)}', file=sys.stderr)
                continue
            cams = rig.build_cameras(frame.lenses, surface_height=frame.surface_height)
            sizes = np.array([[cams[c.name].lens.width, cams[c.name].lens.height] for c in rig.cameras], float)
            front = FrontEnd([cams[c.name] for c in rig.cameras], [c.distortion for c in rig.cameras])
        out = front.process(frame.images)
        for p in out.problems:
            print(f'learn-distortion: frame at {frame.stamp_ns / 1e9:.3f} s: {p}', file=sys.stderr)
        outputs.append(out)
        reported += 1
        if reported % 10 == 0:
            sys.stderr.write(f'\rlearn-distortion: {reported} frames, {len(out.ids)} tracks alive')
    sys.stderr.write('\n')
    if front is None:
        raise InputError(f'{args.bag}: no usable frames (no image pairs with CameraInfo)')
    front.close()
    _, table = track_table(outputs, len(rig.cameras))
    batch = learn_distortion(table, min_frames=args.min_frames)  # the cross-view correlation, and a comparison
    learned = learn_online(table, np.stack([c.distortion.covariance for c in rig.cameras]),
                           settings.pipeline.accumulator.lag1, min_frames=args.min_frames, image_sizes=sizes)
    print(describe_online(learned, batch, [c.name for c in rig.cameras]))
    shapes = {} if learned.shape is None else {c.name: learned.shape.ratios[v] for v, c in enumerate(rig.cameras)}
    _write(Path(args.params), Path(args.output), args.node,
           {c.name: learned.covariance[v] for v, c in enumerate(rig.cameras)}, float(np.mean(learned.lag1)),
           batch.cross_view, shapes)
    print(f'wrote {args.output}')
    return 0


def _write(src: Path, dst: Path, node: str | None, covariances: dict[str, Any], lag1: float,
           cross_view: np.ndarray, shapes: dict[str, np.ndarray]) -> None:
    """``src`` with each camera's <camera>.distortion.covariance and .distortion.shape (``shapes``: the ratios
    over the image), distortion.lag1 and distortion.cross_view (each unless NaN: too few frames for it) set
    in its text (comments, layout and every other line kept), written to ``dst``."""
    try:
        text = src.read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f'{src}: cannot be read ({getattr(exc, "strerror", None) or exc})') from None
    values: dict[str, Any] = {f'{name}.distortion.covariance': [round(float(v), 4) for v in cov.reshape(-1)]
                              for name, cov in covariances.items()}
    values.update({f'{name}.distortion.shape': [round(float(v), 3) for v in ratios.reshape(-1)]
                   for name, ratios in shapes.items()})
    if np.isfinite(lag1):
        param = BY_NAME['distortion.lag1']
        values['distortion.lag1'] = round(float(np.clip(lag1, param.low, param.high)), 3)
    else:
        print('learn-distortion: too few consecutive frames for the temporal correlation; distortion.lag1 '
              'left as it is', file=sys.stderr)
    if np.isfinite(cross_view).all():
        values['distortion.cross_view'] = [round(float(np.clip(c, -0.99, 0.99)), 3) for c in cross_view]
    else:
        print('learn-distortion: too few samples common to both views for their correlation; '
              'distortion.cross_view left as it is', file=sys.stderr)
    try:
        text = set_parameters(text, values, node=node)
    except WavyError as exc:
        raise type(exc)(f'{src}: {exc}') from None
    try:
        dst.write_text(text, encoding='utf-8')
    except OSError as exc:
        raise OutputError(f'{dst}: cannot be written ({exc.strerror or exc})') from None
