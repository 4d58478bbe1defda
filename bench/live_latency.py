"""Live latency of the node at 30 Hz, png and raw input: image stamp -> PointCloud2 published (issue 18).

The node runs in this process (its own rclpy context, a unique domain id, discovery on
localhost); ``wavy-triangulation play bags/pool --loop`` publishes the bag in real time
(30 Hz stereo, live stamps) from a subprocess, as a camera driver would. After
``SECONDS`` the player is stopped and the node's per-frame latencies (publish time minus
the image's header stamp) and drops are read. The first ``WARMUP`` frames (the first
births, thread start-up) are left out of the steady-state figures and reported apart.
The node runs as its ``main`` does: a single-threaded executor (a multi-threaded one
spends the GIL the pipeline needs: 10x slower here) and the default ``processing_queue``
of 1 (the newest frame always wins). Extra ``--ros-args`` may follow, e.g.
``python bench/live_latency.py -p processing_queue:=4``.

One run measures two transports one after the other, each with its own player subprocess
and node: ``raw`` (``play --decompress``: raw ``sensor_msgs/Image``, what a camera driver
publishes) and ``png`` (the bag's png CompressedImages as recorded; the node decodes them,
~2.8 ms per image, one of them on the critical path). Per transport ``<t>``:
``latency_p50_ms_<t>``, ``latency_p95_ms_<t>``, ``latency_max_ms_<t>`` (steady state),
``latency_p95_ms_with_warmup_<t>``, ``processing_p50_ms_<t>`` / ``processing_p95_ms_<t>``
(``Pipeline.process`` time per frame), ``frames_processed_<t>`` of ``frames_offered``
(``SECONDS`` x 30) and ``drops_<t>`` (pairing losses and frames dropped while busy). The
unsuffixed ``latency_p95_ms`` etc. (read by ``bench/end_to_end.py``) are the first
transport's: raw by default. ``--compressed`` measures png only, ``--raw`` raw only (the
unsuffixed names are then that transport's). Targets (issue 18): ``latency_p95_ms_raw`` and
``latency_p95_ms_png`` <= 40 ms. About a minute.

Run: python bench/live_latency.py [--compressed | --raw] [--ros-args ...]
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

DOMAIN = 150 + os.getpid() % 50
os.environ['ROS_DOMAIN_ID'] = str(DOMAIN)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
from wavy_triangulation.ros.dds_profile import apply_profile  # noqa: E402
apply_profile()  # as run and play do (ros/dds_profile.py): before any participant exists

import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import emit  # noqa: E402

from wavy_triangulation.ros.node import TriangulationNode  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
BAG, PARAMS = REPO / 'bags' / 'pool', REPO / 'config' / 'pool_rig.yaml'
SECONDS, WARMUP = 12.0, 15


def measure(compressed: bool, extra: list[str]) -> dict[str, float]:
    """One transport's latency, processing time and drops (module docstring): a fresh rclpy context and
    node, fed for ``SECONDS`` by a ``play --loop`` subprocess."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=DOMAIN, args=['bench', '--ros-args', '--params-file', str(PARAMS), *extra])
    node = TriangulationNode(context=ctx)
    executor = SingleThreadedExecutor(context=ctx)  # what rclpy.spin (the node's main) uses
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    env = {**os.environ, 'PYTHONPATH': str(REPO)}
    transport = [] if compressed else ['--decompress']
    player = subprocess.Popen([sys.executable, '-m', 'wavy_triangulation.cli', 'play', str(BAG), '--loop',
                               '--wait', '10', *transport], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        time.sleep(SECONDS)
    finally:
        player.send_signal(signal.SIGINT)
        player.wait(timeout=10)
    node.wait_idle(5.0)
    lat, proc = np.array(node.latencies_ms), np.array(node.processing_ms)
    name = 'png' if compressed else 'raw'
    print(f'{name} stats:', node.stats, file=sys.stderr)
    print(f'{name} processing ms:', np.round(proc, 1).tolist(), file=sys.stderr)
    diag = node.diagnostics_values()
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    spinner.join(timeout=5.0)
    return summary(lat, proc, float(diag.get('drops', float('nan'))))


def summary(lat: np.ndarray, proc: np.ndarray, drops: float) -> dict[str, float]:
    """The steady-state (after ``WARMUP`` frames) latency and processing percentiles of one run."""
    if not len(lat):
        nan = float('nan')
        return {'frames_processed': 0.0, 'latency_p50_ms': nan, 'latency_p95_ms': nan, 'latency_max_ms': nan,
                'latency_p95_ms_with_warmup': nan, 'processing_p50_ms': nan, 'processing_p95_ms': nan,
                'drops': drops}
    steady = lat[WARMUP:] if len(lat) > WARMUP + 10 else lat
    work = proc[WARMUP:] if len(proc) > WARMUP else proc
    return {'frames_processed': float(len(lat)), 'latency_p50_ms': float(np.percentile(steady, 50)),
            'latency_p95_ms': float(np.percentile(steady, 95)), 'latency_max_ms': float(steady.max()),
            'latency_p95_ms_with_warmup': float(np.percentile(lat, 95)),
            'processing_p50_ms': float(np.percentile(work, 50)),
            'processing_p95_ms': float(np.percentile(work, 95)), 'drops': drops}


def main() -> None:
    args = sys.argv[1:]
    flags = {'--compressed', '--raw'}
    extra = [a for a in args if a not in flags]  # e.g. -p processing_queue:=1
    transports = ['png'] if '--compressed' in args else ['raw'] if '--raw' in args else ['raw', 'png']
    metrics: dict[str, float] = {}
    for i, name in enumerate(transports):
        run = measure(name == 'png', extra)
        print(f'{name}: ' + ', '.join(f'{k} {v:.4g}' for k, v in run.items()))
        metrics.update({f'{k}_{name}': v for k, v in run.items()})
        if i == 0:  # the names end_to_end and older runs read: the first transport's
            metrics.update(run)
            metrics['compressed_transport'] = float(name == 'png')
        time.sleep(1.0)
    metrics['frames_offered'] = SECONDS * 30.0
    for k, v in metrics.items():
        print(f'{k}: {v:.4g}')
    emit('live_latency', metrics, {f'latency_p95_ms_{t}': (metrics[f'latency_p95_ms_{t}'], '<=', 40.0)
                                   for t in transports})


if __name__ == '__main__':
    main()
