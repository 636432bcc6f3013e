"""Small file helpers of the format: atomic json, directory fsync, the finite-value check."""

from __future__ import annotations

import ctypes
import errno
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from datamodules.errors import CorruptFileError, NonFiniteError


def write_json(path: Path, obj: Any) -> None:
    """Write via a temp file + fsync + rename so a reader never sees half a json (the temp name is
    per process: ranks of one run writing the same file do not share it)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    with open(tmp, "w") as fh:
        json.dump(obj, fh, indent=2)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


_RENAME_NOREPLACE = 1  # linux/fs.h
_AT_FDCWD = -100


def _renameat2():
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    return fn


_RENAMEAT2 = _renameat2()


def rename_no_replace(src: Path, dst: Path) -> None:
    """Rename src onto dst only if dst does not exist; FileExistsError otherwise.

    ``os.rename`` of a directory silently replaces an existing empty directory (and a file replaces a
    file): this never does. Linux ``renameat2(RENAME_NOREPLACE)`` makes the check and the rename one
    step; where it is missing (other systems, file systems without it) the check comes just before.
    """
    if _RENAMEAT2 is not None:
        if _RENAMEAT2(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), _RENAME_NOREPLACE) == 0:
            return
        err = ctypes.get_errno()
        if err == errno.EEXIST:
            raise FileExistsError(err, f"{dst} exists; refusing to replace it", str(dst))
        if err not in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
            raise OSError(err, os.strerror(err), str(src), None, str(dst))
    if os.path.lexists(dst):
        raise FileExistsError(errno.EEXIST, f"{dst} exists; refusing to replace it", str(dst))
    os.rename(src, dst)


def read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise CorruptFileError(f"invalid json ({err})", file=path) from err


def fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def check_finite(key: str, values: np.ndarray, *, episode: int, file: Path | None, offset: int = 0) -> None:
    """offset: frame index of values[0] in the episode (values may be one chunk of it)."""
    if values.dtype.kind != "f":
        return
    bad = ~np.isfinite(values.reshape(len(values), -1)).all(axis=1)
    if bad.any():
        first = int(np.argmax(bad))
        raise NonFiniteError(
            f"NaN/inf in {int(bad.sum())} frame(s)",
            file=file,
            episode=episode,
            key=key,
            frame=first + offset,
            value=values[first].reshape(-1)[~np.isfinite(values[first].reshape(-1))][:4].tolist(),
            expected="finite values",
        )
