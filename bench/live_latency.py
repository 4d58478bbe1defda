"""Live latency of the node at 30 Hz: image stamp -> PointCloud2 published.

The node runs in this process (its own rclpy context, a unique domain id, discovery on
localhost); ``wavy-triangulation play bags/pool --loop`` publishes the bag in real time
(30 Hz stereo, live stamps) from a subprocess, as a camera driver would. After
``SECONDS`` the player is stopped and the node's per-frame latencies (publish time minus
the image's header stamp) and drops are read. The first ``WARMUP`` frames (the first
births, thread start-up) are left out of the steady-state figures and reported apart.
The node runs as its ``main`` does: a single-threaded executor (a multi-threaded one
spends the GIL the pipeline needs: 10x slower here) and the default ``processing_queue``
of 1 (the newest frame always wins). Extra ``--ros-args`` may follow, e.g.
``python bench/live_latency.py -p processing_queue:=4``. The player publishes the images raw
(``play --decompress``: what a camera driver publishes); ``--compressed`` plays the bag's png
CompressedImages as recorded (the node then decodes them, ~2.8 ms per image, one of them on
the critical path). Target: p95 <= 50 ms at 30 Hz.

Run: python bench/live_latency.py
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


def main() -> None:
    ctx = rclpy.Context()
    args = sys.argv[1:]
    compressed = '--compressed' in args  # the bag's png images as recorded; default: raw, as a camera driver
    extra = [a for a in args if a != '--compressed']  # e.g. -p processing_queue:=1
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
    time.sleep(SECONDS)
    player.send_signal(signal.SIGINT)
    player.wait(timeout=10)
    node.wait_idle(5.0)
    lat = np.array(node.latencies_ms)
    proc = np.array(node.processing_ms)
    print('stats:', node.stats, file=sys.stderr)

    print('processing ms:', np.round(proc, 1).tolist(), file=sys.stderr)
    diag = node.diagnostics_values() if hasattr(node, 'diagnostics_values') else {}
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    steady = lat[WARMUP:] if len(lat) > WARMUP + 10 else lat
    metrics = {'frames_processed': float(len(lat)), 'latency_p50_ms': float(np.percentile(steady, 50)),
               'latency_p95_ms': float(np.percentile(steady, 95)), 'latency_max_ms': float(steady.max()),
               'latency_p95_ms_with_warmup': float(np.percentile(lat, 95)),
               'processing_p50_ms': float(np.percentile(proc[WARMUP:] if len(proc) > WARMUP else proc, 50)),
               'processing_p95_ms': float(np.percentile(proc[WARMUP:] if len(proc) > WARMUP else proc, 95)),
               'drops': float(diag.get('drops', float('nan'))) if isinstance(diag, dict) else float('nan'),
               'frames_offered': SECONDS * 30.0}
    for k, v in metrics.items():
        print(f'{k}: {v:.4g}')
    metrics['compressed_transport'] = float(compressed)
    emit('live_latency', metrics, {'latency_p95_ms': (metrics['latency_p95_ms'], '<=', 50.0)})


if __name__ == '__main__':
    main()
