"""Fast DDS transports of this package's own processes: the shipped profile, unless the user set one.

Fast DDS's defaults (UDPv4 + shared memory) lose best-effort 640x480 images (a 512 kB shared
memory segment, 208 kB socket buffers); replacing them (``FASTDDS_BUILTIN_TRANSPORTS=LARGE_DATA``:
TCP + shared memory) cut off every participant on default settings. ``fastdds_profile.xml``
keeps UDPv4 + shared memory, so rviz2, a user's node or a camera driver on any host talks to
ours, with buffers that hold images (the measurements are in the file).

:func:`apply_profile` points Fast DDS at that file through the environment, which it reads
when the first participant is created: call it before ``rclpy.init``. Whatever the user set
wins: a profile file (``FASTRTPS_DEFAULT_PROFILES_FILE``, ``FASTDDS_DEFAULT_PROFILES_FILE``, or
``DEFAULT_FASTRTPS_PROFILES.xml`` in the working directory, which Fast DDS loads by itself),
``FASTDDS_BUILTIN_TRANSPORTS``, or another ``RMW_IMPLEMENTATION``.
"""
from __future__ import annotations

import os
from collections.abc import MutableMapping
from dataclasses import dataclass
from pathlib import Path

PROFILE = Path(__file__).with_name('fastdds_profile.xml')
PROFILE_VARIABLE = 'FASTRTPS_DEFAULT_PROFILES_FILE'  # the name Fast DDS 2.x (ROS 2 Jazzy) reads
USER_VARIABLES = (PROFILE_VARIABLE, 'FASTDDS_DEFAULT_PROFILES_FILE', 'FASTDDS_BUILTIN_TRANSPORTS')
WORKING_DIRECTORY_PROFILES = ('DEFAULT_FASTRTPS_PROFILES.xml', 'DEFAULT_FASTDDS_PROFILES.xml')
FASTRTPS_RMW = 'rmw_fastrtps_cpp'


@dataclass(frozen=True)
class TransportSetup:
    """What :func:`apply_profile` did: ``applied`` the shipped profile, or why not (``reason``)."""

    applied: bool
    reason: str


def apply_profile(environ: MutableMapping[str, str] | None = None, cwd: Path | None = None) -> TransportSetup:
    """Set ``FASTRTPS_DEFAULT_PROFILES_FILE`` to the shipped profile unless the user configured Fast DDS.

    ``environ`` defaults to ``os.environ`` (what the process's participants will read), ``cwd``
    to the working directory."""
    env = os.environ if environ is None else environ
    for name in USER_VARIABLES:
        if env.get(name):
            return TransportSetup(False, f'{name} is set')
    rmw = env.get('RMW_IMPLEMENTATION')
    if rmw and rmw != FASTRTPS_RMW:
        return TransportSetup(False, f'RMW_IMPLEMENTATION is {rmw}')
    if env.get('SKIP_DEFAULT_XML_FILE') != '1':
        here = Path.cwd() if cwd is None else cwd
        for name in WORKING_DIRECTORY_PROFILES:
            if (here / name).is_file():
                return TransportSetup(False, f'{name} is in the working directory')
    if not PROFILE.is_file():  # a broken install: Fast DDS would fail on a missing file, defaults work
        return TransportSetup(False, f'{PROFILE} is missing')
    env[PROFILE_VARIABLE] = str(PROFILE)
    return TransportSetup(True, f'{PROFILE_VARIABLE}={PROFILE}')
