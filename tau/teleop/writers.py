"""Streaming writers of the raw format (datamodules/raw.py) and the atomic take directory.

A take (one attempt at an episode) is written into a hidden temporary directory inside RAW_DIR
(``.<episode>.take<k>.<pid>.tmp``; the converter ignores hidden directories) while it is recorded, with
bounded memory: video frames are encoded as they arrive, tactile and joint samples are appended to
``.npy`` files whose header is rewritten with the final row count on close. ``commit`` renames the
directory onto ``RAW_DIR/<episode>`` (refusing any existing entry, an empty directory included);
``discard`` removes it (only this take's own directory), so a discarded or crashed take never
appears as an episode.
"""

from __future__ import annotations

import ast
import os
import shutil
import struct
import tempfile
from pathlib import Path

import numpy as np

from datamodules.format.io import rename_no_replace
from datamodules.raw import save_npy
from datamodules.video import VideoConfig, VideoFileWriter

NPY_MAGIC = b"\x93NUMPY\x01\x00"  # format version 1.0: uint16 header length
NPY_ALIGN = 64  # numpy pads headers so the data starts 64-byte aligned


def npy_header(dtype: np.dtype, shape: tuple[int, ...], total: int) -> bytes:
    """A version-1.0 .npy header of exactly ``total`` bytes (space padded, newline terminated)."""
    text = repr({"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": tuple(shape)})
    body = text.encode("latin1")
    pad = total - len(NPY_MAGIC) - 2 - len(body) - 1
    if pad < 0:
        raise ValueError(f"npy header {text!r} does not fit in {total} bytes")
    body += b" " * pad + b"\n"
    return NPY_MAGIC + struct.pack("<H", len(body)) + body


def reserved_header_size(dtype: np.dtype, row_shape: tuple[int, ...]) -> int:
    """Header bytes that fit any row count up to 10^15, rounded up to the alignment."""
    longest = len(npy_header(dtype, (10**15, *row_shape), 1 << 16).rstrip(b" \n")) + 1
    return -(-longest // NPY_ALIGN) * NPY_ALIGN


class NpyAppender:
    """Appends rows of a fixed shape and dtype to a standard .npy file; ``close`` fixes the count."""

    def __init__(self, path: Path, dtype: np.dtype, row_shape: tuple[int, ...]) -> None:
        self.path, self.dtype, self.row_shape = Path(path), np.dtype(dtype), tuple(row_shape)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.header_size = reserved_header_size(self.dtype, self.row_shape)
        self.file = open(self.path, "xb")  # noqa: SIM115 -- closed in close(); "x": never overwrite
        self.file.write(npy_header(self.dtype, (0, *self.row_shape), self.header_size))
        self.rows = 0

    def append(self, row: np.ndarray) -> None:
        row = np.asarray(row)
        if row.shape != self.row_shape:
            raise ValueError(f"{self.path}: row shape {row.shape}, expected {self.row_shape}")
        self.file.write(np.ascontiguousarray(row, dtype=self.dtype).tobytes())
        self.rows += 1

    def close(self) -> None:
        if self.file.closed:
            return
        self.file.seek(0)
        self.file.write(npy_header(self.dtype, (self.rows, *self.row_shape), self.header_size))
        self.file.flush()
        os.fsync(self.file.fileno())
        self.file.close()


class VideoAppender:
    """One camera stream: h264 frames encoded as they arrive (datamodules.video), 1 keyframe/s."""

    def __init__(self, path: Path, fps: float, height: int, width: int) -> None:
        if Path(path).exists():
            raise FileExistsError(f"{path} exists; a recorder never overwrites")
        rate = max(1, round(fps))  # the container's nominal rate only: the host timestamps are the truth
        self.writer = VideoFileWriter(Path(path), rate, height, width, VideoConfig(gop=rate))
        self.shape = (height, width, 3)
        self.rows = 0

    def append(self, frame: np.ndarray) -> None:
        if frame.shape != self.shape or frame.dtype != np.uint8:
            raise ValueError(f"{self.writer.path}: frame {frame.dtype} {frame.shape}, expected uint8 {self.shape}")
        self.writer.append(frame[None])
        self.rows += 1

    def close(self) -> None:
        self.writer.close()


def warm_up_video_encoder(height: int, width: int) -> None:
    """Encode two frames into a scratch file: the encoder's one-time start-up (~0.15 s here) then
    does not stall the first take's camera threads."""
    with tempfile.TemporaryDirectory(prefix="tau-warmup-") as tmp:
        writer = VideoAppender(Path(tmp) / "warmup.mp4", 15, height, width)
        for _ in range(2):
            writer.append(np.zeros((height, width, 3), np.uint8))
        writer.close()


class StreamFile:
    """The files of one stream in a take: values (video or .npy) + host timestamps (float64)."""

    def __init__(self, take_dir: Path, stream: str, kind: str, first: np.ndarray, fps: float, dtype=None) -> None:
        self.stream = stream
        if kind == "camera":
            self.values = VideoAppender(take_dir / f"{stream}.mp4", fps, first.shape[0], first.shape[1])
        else:
            self.values = NpyAppender(take_dir / f"{stream}.npy", dtype or first.dtype, first.shape)
        self.ts_path = take_dir / f"{stream}.timestamps.npy"
        self.timestamps: list[float] = []

    def append(self, t: float, value: np.ndarray) -> None:
        self.values.append(value)
        self.timestamps.append(t)

    def close(self) -> None:
        self.values.close()
        save_npy(self.ts_path, np.asarray(self.timestamps, dtype=np.float64))


class Take:
    """The temporary directory of one take of episode ``name`` inside ``root``."""

    def __init__(self, root: Path, name: str, attempt: int | str) -> None:
        self.root, self.name, self.attempt = Path(root), name, attempt
        self.final = self.root / name
        if self.final.exists():
            raise FileExistsError(f"episode directory {self.final} exists; a recorder never overwrites")
        self.dir = self.root / f".{name}.take{attempt}.tmp"
        self.dir.mkdir()  # raises if it exists: a take directory is always our own, fresh one

    def commit(self) -> Path:
        fsync_dir(self.dir)
        try:
            rename_no_replace(self.dir, self.final)  # never onto an existing entry, not even an empty directory
        except FileExistsError:
            raise FileExistsError(
                f"episode directory {self.final} appeared during the take; kept the take at {self.dir}"
            ) from None
        fsync_dir(self.root)
        return self.final

    def discard(self) -> None:
        if self.dir.exists():
            shutil.rmtree(self.dir)


def fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def read_npy_shape(path: Path) -> tuple[int, ...]:
    """Shape from a .npy header without reading the data (used by tests and the commit check)."""
    with open(path, "rb") as f:
        f.seek(len(NPY_MAGIC))
        (length,) = struct.unpack("<H", f.read(2))
        return tuple(ast.literal_eval(f.read(length).decode("latin1"))["shape"])
