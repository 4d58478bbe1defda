"""wavy_triangulation: seeing out of the water with a submerged camera rig.

The core subpackages (``geometry`` and, later, ``estimation``, ``vision``,
``pipeline``) are plain numpy/OpenCV and never import rclpy.

Importing the package before numpy sets ``OPENBLAS_NUM_THREADS=1`` unless it is set already:
every matrix here is 3x3 to 7x7, which BLAS threads never speed up, while their busy-waiting
took ~8 ms of CPU per stereo pair from the frame loop's other threads (``replay --profile``:
the process's other threads 10.6 -> 2.7 ms per pair on the pool bag). Set it yourself to
override; numpy imported first keeps its own setting.
"""
import os as _os

_os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

__version__ = '0.1.0'
