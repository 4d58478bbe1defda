"""The node talks to participants on stock ROS 2 settings, on one host and across hosts (issue 13.6).

The node is ``wavy-triangulation run`` (its own Fast DDS set-up: ros/dds_profile.py); the other
side is ``stock_participant.py`` started with a clean environment (no FASTDDS_* or profile
variables: Fast DDS defaults, as rviz2, ``ros2 topic echo`` or a camera driver), which publishes
the pool bag's frames as raw 640x480 mono8 images at 30 Hz (ROS default QoS) and counts the
node's PointCloud2 with a best-effort subscription. Discovery is Fast DDS's default (SUBNET,
multicast) on a domain id of this test process.

Tolerances (best effort: a sample may be lost where a buffer is full, nothing is resent):
the node receives at least 85 % of the images (93-100 % measured here with five other jobs on
the two cores, where its executor thread may fall behind a best-effort history of 5; the former
LARGE_DATA setting received none from a stock publisher); it processes what its worker
can (at 30 Hz on a shared 2-core machine it drops the older of two waiting frames by design),
at least 10 frames; the stock subscriber receives at least 90 % of the clouds the node
published (clouds are small: 100 % measured).

Across hosts: two network namespaces joined by a veth pair made here, each process also with a
private /dev/shm (another host shares no memory), node in one, stock participant in the other.
That needs root (CAP_NET_ADMIN, CAP_SYS_ADMIN), iproute2 and unshare; otherwise it is skipped
with the reason.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
BAG, PARAMS = REPO / 'bags' / 'pool', REPO / 'config' / 'pool_rig.yaml'
STOCK = Path(__file__).with_name('stock_participant.py')
DOMAIN = 20 + os.getpid() % 70
FRAMES = 90  # 3 s of 30 Hz stereo
MIN_IMAGES, MIN_CLOUDS, MIN_PROCESSED = 0.85, 0.9, 10
_STOPPED = re.compile(r'stopped: (\d+) images received, (\d+) frames processed, (\d+) clouds published')
_FASTDDS_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE', 'FASTDDS_BUILTIN_TRANSPORTS',
                      'RMW_FASTRTPS_USE_QOS_FROM_XML', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_STATIC_PEERS')


@pytest.fixture(scope='module')
def frames(tmp_path_factory) -> Path:
    """The pool bag's 30 stereo frames as mono8 arrays plus its CameraInfo fields, in an .npz."""
    import cv2

    from wavy_triangulation.bag.reader import read_messages
    out: dict[str, object] = {'left': [], 'right': []}
    for item in read_messages(BAG):
        cam = item.topic.split('/')[2] if item.topic.startswith('/stereo/') else None
        if item.topic.endswith('/image_raw/compressed'):
            grey = cv2.imdecode(np.asarray(item.message.data, np.uint8), cv2.IMREAD_GRAYSCALE)
            out[cam].append(grey)  # type: ignore[union-attr]
        elif item.topic.endswith('/camera_info') and f'{cam}_k' not in out:
            m = item.message
            out.update({f'{cam}_k': m.k, f'{cam}_d': m.d, f'{cam}_r': m.r, f'{cam}_p': m.p,
                        f'{cam}_model': m.distortion_model, 'size': (m.height, m.width)})
    assert len(out['left']) == len(out['right']) == 30 and out['left'][0].shape == (480, 640)  # type: ignore
    path = tmp_path_factory.mktemp('stock') / 'frames.npz'
    np.savez(path, **{k: np.asarray(v) for k, v in out.items()})
    return path


def _node_env() -> dict[str, str]:
    """This environment without any Fast DDS setting: the node's own set-up is under test."""
    env = {k: v for k, v in os.environ.items() if k not in _FASTDDS_VARIABLES}
    env.update(PYTHONPATH=str(REPO), ROS_DOMAIN_ID=str(DOMAIN))
    return env


def _stock_env() -> dict[str, str]:
    """A clean environment: what a user's shell has, with a ROS domain of this test."""
    env = {k: os.environ[k] for k in ('PATH', 'HOME', 'LANG') if k in os.environ}
    env['ROS_DOMAIN_ID'] = str(DOMAIN)
    return env


def _exchange(frames: Path, tmp_path: Path, node_prefix: list[str], stock_prefix: list[str]) -> tuple[dict, dict]:
    """Run the node and the stock participant; the node's counts and the stock side's JSON."""
    node = subprocess.Popen([*node_prefix, sys.executable, '-m', 'wavy_triangulation.cli', 'run', '--params',
                             str(PARAMS)], cwd=REPO, env=_node_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    out_json = tmp_path / 'stock.json'
    try:
        stock = subprocess.run([*stock_prefix, sys.executable, str(STOCK), '--frames', str(frames), '--count',
                                str(FRAMES), '--out', str(out_json)], cwd=tmp_path, env=_stock_env(),
                               capture_output=True, text=True, timeout=90)
    finally:
        node.send_signal(signal.SIGINT)
        try:
            log, _ = node.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            node.kill()
            log, _ = node.communicate()
    assert stock.returncode == 0 and out_json.is_file(), stock.stderr[-2000:]
    seen = json.loads(out_json.read_text())
    assert seen['matched'], f'the node never subscribed to the stock images: {seen}\n{log[-1500:]}'
    assert seen['frames_published'] == FRAMES
    assert seen['clouds_received'] > 0, f'the stock subscriber received no cloud: {seen}\n{log[-1500:]}'
    match = _STOPPED.search(log)
    assert match, log[-2000:]
    counts = dict(zip(('images', 'processed', 'clouds'), map(int, match.groups())))
    return counts, {**seen, 'node_log': log}


def _check(counts: dict, seen: dict) -> None:
    offered = 2 * FRAMES
    assert counts['images'] >= MIN_IMAGES * offered, (counts, seen['node_log'][-1500:])
    assert counts['processed'] >= MIN_PROCESSED, (counts, seen['node_log'][-1500:])
    assert counts['clouds'] >= counts['processed'] and counts['clouds'] > 0
    assert seen['clouds_received'] >= MIN_CLOUDS * counts['clouds'], (counts, seen)


def test_stock_participant_on_this_host(frames, tmp_path):
    counts, seen = _exchange(frames, tmp_path, [], [])
    print(f'\nsame host: node received {counts["images"]}/{2 * FRAMES} images, processed {counts["processed"]}, '
          f'published {counts["clouds"]} clouds; stock subscriber received {seen["clouds_received"]}')
    _check(counts, seen)


# ------------------------------------------------------------------ across hosts
def _run(*cmd: str) -> subprocess.CompletedProcess:
    return subprocess.run(list(cmd), capture_output=True, text=True, timeout=20)


@pytest.fixture
def two_hosts():
    """Two network namespaces joined by a veth pair (10.213.0.1 / .2, multicast routed); the command
    prefixes that run a process in each with a private /dev/shm."""
    if not sys.platform.startswith('linux') or not shutil.which('ip') or not shutil.which('unshare'):
        pytest.skip('the cross-host case needs Linux with iproute2 (ip) and util-linux (unshare)')
    tag = f'{os.getpid() % 100000}'
    names = (f'wtA{tag}', f'wtB{tag}')
    veth = (f'wtva{tag}', f'wtvb{tag}')
    made: list[str] = []
    try:
        for ns in names:
            res = _run('ip', 'netns', 'add', ns)
            if res.returncode != 0:
                pytest.skip(f'cannot create network namespaces here (needs root / CAP_NET_ADMIN): '
                            f'{res.stderr.strip()}')
            made.append(ns)
        steps = [('ip', 'link', 'add', veth[0], 'type', 'veth', 'peer', 'name', veth[1])]
        for i, (ns, dev) in enumerate(zip(names, veth)):
            steps += [('ip', 'link', 'set', dev, 'netns', ns),
                      ('ip', '-n', ns, 'addr', 'add', f'10.213.0.{i + 1}/24', 'dev', dev),
                      ('ip', '-n', ns, 'link', 'set', 'lo', 'up'),
                      ('ip', '-n', ns, 'link', 'set', dev, 'up'),
                      ('ip', '-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', dev)]
        for step in steps:
            res = _run(*step)
            if res.returncode != 0:
                pytest.skip(f'cannot join network namespaces by a veth pair here: {" ".join(step)}: '
                            f'{res.stderr.strip()}')
        private_shm = ['unshare', '-m', 'sh', '-c', 'mount -t tmpfs tmpfs /dev/shm && exec "$@"', 'sh']
        probe = _run('ip', 'netns', 'exec', names[0], *private_shm, 'true')
        if probe.returncode != 0:
            pytest.skip(f'cannot give a process its own /dev/shm here (needs CAP_SYS_ADMIN): {probe.stderr.strip()}')
        yield [['ip', 'netns', 'exec', ns, *private_shm] for ns in names]
    finally:
        for ns in made:
            _run('ip', 'netns', 'del', ns)  # the veth pair goes with its namespace


def test_stock_participant_on_another_host(frames, tmp_path, two_hosts):
    node_host, stock_host = two_hosts
    counts, seen = _exchange(frames, tmp_path, node_host, stock_host)
    print(f'\nacross hosts: node received {counts["images"]}/{2 * FRAMES} images, processed '
          f'{counts["processed"]}, published {counts["clouds"]} clouds; stock subscriber received '
          f'{seen["clouds_received"]}')
    _check(counts, seen)
