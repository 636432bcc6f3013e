"""Small file helpers of the format: atomic json, directory fsync, the finite-value check."""

from __future__ import annotations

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
