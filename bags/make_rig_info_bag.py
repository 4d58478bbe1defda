"""Write bags/pool_rig_info: the pool rig's CameraInfo (30 Hz) and FluidPressure (10 Hz), 2 s.

A stand-in for the rig's recorded calibration topics until the simulator's
image bags exist. Run from the repository root:

    python bags/make_rig_info_bag.py --output bags/pool_rig_info
"""
from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

FPS, SECONDS, PRESSURE_HZ = 30, 2.0, 10
START_NS = 1_700_000_000_000_000_000
DEPTH_M, RHO, G, P_ATM = 0.15, 1000.0, 9.80665, 101325.0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--output', type=Path, default=Path('bags/pool_rig_info'))
    out = parser.parse_args().output
    if out.exists():
        shutil.rmtree(out)
    ts = get_typestore(Stores.ROS2_JAZZY)
    CameraInfo = ts.types['sensor_msgs/msg/CameraInfo']
    FluidPressure = ts.types['sensor_msgs/msg/FluidPressure']
    Header = ts.types['std_msgs/msg/Header']
    Time = ts.types['builtin_interfaces/msg/Time']
    RegionOfInterest = ts.types['sensor_msgs/msg/RegionOfInterest']

    def header(ns: int, frame: str):
        return Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id=frame)

    def info(ns: int, frame: str, cx: float):
        k = np.array([500.0, 0.0, cx, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0])
        p = np.array([500.0, 0.0, cx, 0.0, 0.0, 500.0, 240.0, 0.0, 0.0, 0.0, 1.0, 0.0])
        return CameraInfo(header=header(ns, frame), height=480, width=640, distortion_model='plumb_bob',
                          d=np.array([-0.08, 0.02, 0.0, 0.0, 0.0]), k=k, r=np.eye(3).reshape(-1), p=p,
                          binning_x=0, binning_y=0,
                          roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))

    with Writer(out, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        left = writer.add_connection('/stereo/left/camera_info', CameraInfo.__msgtype__, typestore=ts)
        right = writer.add_connection('/stereo/right/camera_info', CameraInfo.__msgtype__, typestore=ts)
        press = writer.add_connection('/rig/pressure', FluidPressure.__msgtype__, typestore=ts)
        frames = [START_NS + round(i * 1e9 / FPS) for i in range(int(SECONDS * FPS))]
        events = [(ns, 'left') for ns in frames]
        events += [(ns + 3_000_000, 'right') for ns in frames]  # the right camera fires 3 ms later
        events += [(START_NS + round(i * 1e9 / PRESSURE_HZ), 'p') for i in range(int(SECONDS * PRESSURE_HZ))]
        for ns, kind in sorted(events):
            if kind == 'left':
                writer.write(left, ns, ts.serialize_cdr(info(ns, 'left_optical', 318.0), CameraInfo.__msgtype__))
            elif kind == 'right':
                writer.write(right, ns, ts.serialize_cdr(info(ns, 'right_optical', 322.0), CameraInfo.__msgtype__))
            else:
                msg = FluidPressure(header=header(ns, 'rig'), fluid_pressure=P_ATM + RHO * G * DEPTH_M, variance=4.0)
                writer.write(press, ns, ts.serialize_cdr(msg, FluidPressure.__msgtype__))
    print(f'wrote {out}')


if __name__ == '__main__':
    main()
