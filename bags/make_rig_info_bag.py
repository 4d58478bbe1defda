"""Write bags/pool_rig_info: the pool rig's CameraInfo (30 Hz) and FluidPressure (10 Hz), 2 s.

A stand-in for the rig's recorded calibration topics. Run from the repository root:

    python bags/make_rig_info_bag.py --output bags/pool_rig_info
"""
from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from wavy_triangulation.bag.writer import BagWriter, camera_info, fluid_pressure
from wavy_triangulation.geometry import LensModel
from wavy_triangulation.rig import GRAVITY

FPS, SECONDS, PRESSURE_HZ = 30, 2.0, 10
START_NS = 1_700_000_000_000_000_000
DEPTH_M, RHO, P_ATM = 0.15, 1000.0, 101325.0


def _lens(cx: float) -> LensModel:
    return LensModel(K=np.array([[500.0, 0.0, cx], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]),
                     D=np.array([-0.08, 0.02, 0.0, 0.0, 0.0]), model='plumb_bob', width=640, height=480)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument('--output', type=Path, default=Path('bags/pool_rig_info'))
    out = parser.parse_args().output
    lenses = {'left': _lens(318.0), 'right': _lens(322.0)}
    frames = [START_NS + round(i * 1e9 / FPS) for i in range(int(SECONDS * FPS))]
    events = [(ns, 'left') for ns in frames]
    events += [(ns + 3_000_000, 'right') for ns in frames]  # the right camera fires 3 ms later
    events += [(START_NS + round(i * 1e9 / PRESSURE_HZ), 'p') for i in range(int(SECONDS * PRESSURE_HZ))]
    with BagWriter(out) as bag:
        for ns, kind in sorted(events):
            if kind == 'p':
                bag.write('/rig/pressure', ns, fluid_pressure(P_ATM + RHO * GRAVITY * DEPTH_M, ns, 'rig'))
            else:
                bag.write(f'/stereo/{kind}/camera_info', ns, camera_info(lenses[kind], ns, f'{kind}_optical'))
    print(f'wrote {out}')


if __name__ == '__main__':
    main()
