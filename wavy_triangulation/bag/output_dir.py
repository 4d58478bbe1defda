"""Where an output bag may be written, and the marker that says a directory is one of ours.

Rules (checked before anything is written, every refusal one line naming the path):

* an output that exists is replaced only if it is a bag written by this package (it holds
  :data:`MARKER` and nothing a bag of ours would not hold), and only with ``overwrite``;
* never the current directory, the home directory, ``/``, or any directory containing one of
  them; never a symbolic link;
* never an input, a directory containing an input, or a directory inside an input bag
  directory (a bare ``.mcap``/``.db3`` input counts as its file: the folder holding it is
  refused as output, a sibling of the file is not);
* the bag is written into ``<output>.partial`` beside the output and renamed into place when
  it is complete, so a run that fails or is stopped never destroys a previous good output
  (what it leaves is decided by :class:`~.writer.BagWriter`).
"""
from __future__ import annotations

import os
import shutil
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from .. import __version__
from ..errors import OutputError

MARKER = '.wavy_triangulation'
PARTIAL_SUFFIX = '.partial'
_SIDECARS = {MARKER, 'metadata.yaml', 'ground_truth.json'}
_STORAGE_SUFFIXES = ('.mcap', '.db3')


class OutputRefused(OutputError):
    """An output path that must not be written; the message says why in one line."""


@dataclass(frozen=True)
class OutputPlan:
    """The checked output: the bag's final directory, where it is written first, and whether a
    previous output of ours is there (and may be replaced)."""

    final: Path
    staging: Path
    replaces: bool


def marker_text(command: str = '') -> str:
    """The content of the marker file of a bag written by this package."""
    what = f' ({command})' if command else ''
    return (f'This rosbag2 directory was written by wavy-triangulation {__version__}{what}.\n'
            'wavy-triangulation replaces it only when asked to (--overwrite).\n')


def is_our_bag(path: Path) -> bool:
    """True for a directory (not a link) that holds our marker file."""
    return path.is_dir() and not path.is_symlink() and (path / MARKER).is_file()


def _foreign_entries(path: Path) -> list[str]:
    """Entries of one of our bags that a bag of ours would not hold (somebody else's files)."""
    return sorted(p.name for p in path.iterdir()
                  if not (p.name in _SIDECARS or (p.is_file() and p.suffix in _STORAGE_SUFFIXES)))


def _inside(child: Path, parent: Path) -> bool:
    return child == parent or parent in child.parents


def _check_replaceable(path: Path, shown: str, overwrite: bool, what: str) -> bool:
    """True if ``path`` exists and may be replaced; raises if it exists and may not."""
    if not os.path.lexists(path):
        return False
    if path.is_symlink():
        raise OutputRefused(f'{shown} is a symbolic link; refusing to replace it')
    if not is_our_bag(path):
        raise OutputRefused(f'{shown} exists and is not a bag written by wavy-triangulation; refusing to '
                            'replace it (choose another --output, or remove it yourself)')
    foreign = _foreign_entries(path)
    if foreign:
        listed = ', '.join(foreign[:5]) + (', ...' if len(foreign) > 5 else '')
        raise OutputRefused(f'{shown} is a bag written by wavy-triangulation but also holds other files '
                            f'({listed}); refusing to replace it')
    if not overwrite:
        raise OutputRefused(f'{shown} already holds {what}; pass --overwrite to replace it')
    return True


def plan_output(output: str | Path, *, inputs: Iterable[str | Path] = (), overwrite: bool = False) -> OutputPlan:
    """Check ``output`` against the rules of the module docstring; nothing is touched."""
    shown = str(output)
    if not shown.strip():
        raise OutputRefused('the output path is empty')
    final = Path(os.path.abspath(Path(output).expanduser()))
    if final.is_symlink():
        raise OutputRefused(f'{shown} is a symbolic link; refusing to write an output bag there')
    final = final.resolve()
    if final.parent == final:
        raise OutputRefused(f'refusing to write an output bag to {shown}: it is the file-system root')
    for special, name in ((Path.cwd().resolve(), 'the current directory'),
                          (Path.home().resolve(), 'your home directory')):
        if _inside(special, final):
            how = 'is' if special == final else 'contains'
            raise OutputRefused(f'refusing to write an output bag to {shown}: it {how} {name}')
    staging = final.with_name(final.name + PARTIAL_SUFFIX)
    for item in inputs:
        source = Path(os.path.abspath(Path(item).expanduser())).resolve()
        for target, where in ((final, shown), (staging, str(staging))):  # both are written, then replaced
            if _inside(source, target):
                how = 'is' if source == target else 'contains'
                raise OutputRefused(f'refusing to write the output bag to {where}: it {how} the input {item}')
            if source.is_dir() and _inside(target, source):
                raise OutputRefused(f'refusing to write the output bag to {where}: it is inside the input bag '
                                    f'{item}')
    if final.exists() and not final.is_dir():
        raise OutputRefused(f'{shown} exists and is not a directory; refusing to replace it')
    replaces = _check_replaceable(final, shown, overwrite, 'an earlier output')
    _check_replaceable(staging, str(staging), overwrite, 'the bag of an unfinished earlier run (it is readable)')
    return OutputPlan(final, staging, replaces)


def remove_our_bag(path: Path) -> None:
    """Delete one of our bags (checked again right before: never anything else)."""
    if not os.path.lexists(path):
        return
    if not is_our_bag(path) or _foreign_entries(path):
        raise OutputRefused(f'{path} changed since it was checked and is no longer only a bag of ours; '
                            'refusing to delete it')
    shutil.rmtree(path)
