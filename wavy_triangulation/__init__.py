"""wavy_triangulation: seeing out of the water with a submerged camera rig.

The core subpackages (``geometry`` and, later, ``estimation``, ``vision``,
``pipeline``) are plain numpy/OpenCV and never import rclpy.
"""

__version__ = '0.1.0'
