"""Input files checked before a command does anything: one line naming the file when not usable."""
from __future__ import annotations

from pathlib import Path


def check_text_file(path: str | Path, what: str) -> None:
    """ValueError naming ``path`` if it exists but is not UTF-8 text (``what``: 'parameter file' ...).

    A missing file is left to the reader (it names the file itself)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return
    except IsADirectoryError:
        raise ValueError(f'{what} {path} is a directory, not a file') from None
    try:
        data.decode('utf-8')
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b'\n') + 1
        raise ValueError(f'{what} {path} is not UTF-8 text (byte 0x{data[exc.start]:02x} on line {line})') from None
