"""Atomic writes: build the output under a temporary name beside its target, then rename it into place.

A crash or Ctrl-C at any point leaves either the old file (or directory) or the new one, never half of one;
the temporary is removed on any failure, KeyboardInterrupt included. `os.replace` is atomic within one
filesystem, which a sibling temporary guarantees.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
from pathlib import Path
from typing import Callable


def fsync_dir(root: Path) -> None:
    """Make a rename in `root` durable (a no-op where directories cannot be opened, e.g. Windows)."""
    try:
        fd = os.open(root, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(final: str | os.PathLike, write: Callable[[Path], object], *, fsync: bool = False,
                 mode: int | None = None) -> Path:
    """write(tmp) makes a file or a directory at tmp; it then replaces `final`. fsync: flush the file and the
    rename to disk (datasets, checkpoints); mode: chmod the result (e.g. 0o644)."""
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.parent / f".{final.name}.{os.getpid()}-{secrets.token_hex(4)}.tmp"
    try:
        write(tmp)
        if fsync and tmp.is_file():
            with open(tmp, "rb+") as fh:
                os.fsync(fh.fileno())
        if mode is not None:
            os.chmod(tmp, mode)
        old = None
        if tmp.is_dir() and final.exists():  # a directory cannot be renamed over a non-empty one: move it aside
            old = final.parent / f".{final.name}.{os.getpid()}-{secrets.token_hex(4)}.old"
            os.replace(final, old)
        os.replace(tmp, final)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True) if old.is_dir() else old.unlink(missing_ok=True)
    except BaseException:
        if tmp.is_dir():
            shutil.rmtree(tmp, ignore_errors=True)
        else:
            tmp.unlink(missing_ok=True)
        raise
    if fsync:
        fsync_dir(final.parent)
    return final


def write_bytes_atomic(path: str | os.PathLike, data: bytes | str, **kw) -> Path:
    data = data.encode() if isinstance(data, str) else data
    return atomic_write(path, lambda tmp: tmp.write_bytes(data), **kw)


def write_json_atomic(path: str | os.PathLike, obj, *, allow_nan: bool = True, default=None) -> Path:
    return write_bytes_atomic(path, json.dumps(obj, indent=2, allow_nan=allow_nan, default=default) + "\n")
