"""ament_python package definition for wavy_triangulation."""
from glob import glob

from setuptools import Extension, find_packages, setup

PACKAGE = 'wavy_triangulation'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'test.*', 'bench']),
    package_data={'wavy_triangulation.sim': ['scenarios/*.yaml'], 'wavy_triangulation.ros': ['fastdds_profile.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', [f'resource/{PACKAGE}']),
        (f'share/{PACKAGE}', ['package.xml']),
        (f'share/{PACKAGE}/config', glob('config/*.yaml')),
    ],
    # Runtime dependencies are declared in package.xml (ROS) and pinned in
    # requirements.txt (pip); listing them here would make colcon builds in a
    # ROS install try to resolve PyPI names such as ros-jazzy-rclpy.
    install_requires=['setuptools'],
    # the compiled hot paths (wavy_triangulation/compiled): Python's C API only, GIL released in the loops;
    # optional: without a C compiler the package installs and runs its numpy references.
    # -ffp-contract=off: no fused multiply-add, so float32 patches are numpy's to the bit
    ext_modules=[Extension('wavy_triangulation.compiled.native', ['wavy_triangulation/compiled/native.c'],
                           extra_compile_args=['-O2', '-Wall', '-ffp-contract=off', '-std=c11'], optional=True)],
    # replay-batch schedules on Ray (local or a cluster); optional: the core never imports it
    extras_require={'cluster': ['ray==2.61.0']},
    zip_safe=False,
    maintainer='wavy_triangulation developers',
    maintainer_email='dev@wavy-triangulation.invalid',
    description='Stochastic triangulation through a wavy water surface for submerged camera rigs.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'wavy-triangulation = wavy_triangulation.entry_points:wavy_triangulation',
            'triangulation_node = wavy_triangulation.entry_points:triangulation_node',
        ],
    },
)
