"""A participant on stock ROS 2 settings, as a camera driver and rviz2 would be (run as a script).

It imports only rclpy, the message packages and numpy (never wavy_triangulation) and is
started with a clean environment (no FASTDDS_* or profile variables), so its Fast DDS has
its default transports. It waits until the node subscribes to both image topics, publishes
the frames of ``--frames`` (an .npz of mono8 images and CameraInfo fields, made by the test)
as raw 640x480 ``sensor_msgs/Image`` at ``--rate`` Hz with live stamps (ROS default QoS:
reliable, depth 10, as image_transport publishers), and counts the node's PointCloud2 on
``/wavy_triangulation/points`` (sensor-data QoS: best effort) until ``--drain`` seconds after
the last frame. The counts go to ``--out`` as JSON.

usage: stock_participant.py --frames F.npz --count N --out R.json [--rate 30] [--drain 3] [--wait 40]
"""
from __future__ import annotations

import argparse
import json
import os
import threading
import time

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image, PointCloud2

CAMERAS = ('left', 'right')


def _camera_info(frames: np.lib.npyio.NpzFile, cam: str) -> CameraInfo:
    info = CameraInfo()
    info.header.frame_id = f'{cam}_optical'
    info.height, info.width = (int(v) for v in frames['size'])
    info.distortion_model = str(frames[f'{cam}_model'])
    info.d = [float(v) for v in frames[f'{cam}_d']]
    info.k = [float(v) for v in frames[f'{cam}_k']]
    info.r = [float(v) for v in frames[f'{cam}_r']]
    info.p = [float(v) for v in frames[f'{cam}_p']]
    return info


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument('--frames', required=True)
    ap.add_argument('--count', type=int, required=True)
    ap.add_argument('--out', required=True)
    ap.add_argument('--rate', type=float, default=30.0)
    ap.add_argument('--drain', type=float, default=3.0)
    ap.add_argument('--wait', type=float, default=40.0)
    args = ap.parse_args()
    frames = np.load(args.frames)
    rclpy.init()
    node = Node('stock_camera')
    images = {c: node.create_publisher(Image, f'/stereo/{c}/image_raw', 10) for c in CAMERAS}
    infos = {c: node.create_publisher(CameraInfo, f'/stereo/{c}/camera_info', 10) for c in CAMERAS}
    info_msgs = {c: _camera_info(frames, c) for c in CAMERAS}
    clouds: list[int] = []
    node.create_subscription(PointCloud2, '/wavy_triangulation/points',
                             lambda m: clouds.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec),
                             qos_profile_sensor_data)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    t0 = time.monotonic()
    while (any(p.get_subscription_count() == 0 for p in images.values())
           and time.monotonic() - t0 < args.wait):
        time.sleep(0.05)
    matched_s = time.monotonic() - t0
    matched = all(p.get_subscription_count() > 0 for p in images.values())
    pixels = {c: frames[c] for c in CAMERAS}
    n_bag = len(pixels['left'])
    start = time.monotonic()
    published = 0
    for i in range(args.count if matched else 0):
        stamp = node.get_clock().now().to_msg()
        for c in CAMERAS:
            info_msgs[c].header.stamp = stamp
            infos[c].publish(info_msgs[c])
            msg = Image(height=int(frames['size'][0]), width=int(frames['size'][1]), encoding='mono8',
                        step=int(frames['size'][1]))
            msg.header.stamp, msg.header.frame_id = stamp, f'{c}_optical'
            msg.data = pixels[c][i % n_bag].tobytes()
            images[c].publish(msg)
        published += 1
        delay = start + (i + 1) / args.rate - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    elapsed = time.monotonic() - start
    time.sleep(args.drain)
    result = {'matched': matched, 'matched_after_s': matched_s, 'frames_published': published,
              'publish_s': elapsed, 'clouds_received': len(clouds)}
    with open(args.out, 'w') as f:
        json.dump(result, f)
    executor.shutdown()
    spinner.join(timeout=5.0)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == '__main__':
    main()
    # the results are written: skip the interpreter's teardown, where rclpy's threads
    # sometimes abort ("terminate called without an active exception"); that is not under test
    os._exit(0)
