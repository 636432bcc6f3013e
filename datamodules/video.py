"""Video streams of a LeRobot v3 data set: encode episodes into concatenated mp4 files, and
decode frames by timestamp.

Frame i of an episode lives at `from_timestamp + i / fps` inside its (multi-episode) file.
Decoding seeks to the keyframe at or before the first wanted timestamp and decodes forward;
every returned frame's pts must be within half a frame period of the wanted timestamp,
otherwise a `TimestampError` names the file and the timestamps.

Codec choice: h264 (libx264, crf 18, near-lossless, decodable everywhere) is the default; AV1
(libsvtav1 encode, libdav1d decode; LeRobot's default) is a switch. Measured on 2 CPU cores at
224 px on synthetic footage (benchmarks/data_throughput.py): h264 encode ~640 f/s, decode ~1260 f/s;
AV1 crf 30 encode ~540 f/s, decode ~4000 f/s and far smaller files — the synthetic frames are
too easy to compress for a fair size/quality comparison, so re-measure on real footage before
switching the default. A short GOP (2, as LeRobot) keeps random access cheap.

Fork safety: a decoder opened with frame threads must never be freed in a forked child. Its
threads do not exist there, and `avcodec_free_context` blocks forever in `pthread_cond_destroy` on
their condition variables (the DataLoader deadlock: a worker's garbage collector or a dropped
reference frees a container inherited from the parent). So every open `VideoFrameReader` is
registered, and an `os.register_at_fork` hook closes them all in the parent just before any fork
and runs the garbage collector there, so the child inherits neither an open decoder nor a freed one
awaiting collection; the parent reopens lazily on its next read and a child only ever frees
decoders it opened itself.
"""

from __future__ import annotations

import gc
import os
import weakref
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from datamodules.errors import CorruptFileError, SchemaError, TimestampError

_ENCODERS = {"h264": "libx264", "av1": "libsvtav1"}
_PIX_FMTS = ("yuv420p", "yuv444p")


@dataclass(frozen=True)
class VideoConfig:
    """How camera streams are encoded.

    Args:
        codec: "h264" (libx264, default: fastest decode on CPU) or "av1" (libsvtav1).
        pix_fmt: "yuv420p" (what every player reads; needs even width and height) or "yuv444p".
        crf: constant rate factor; lower is higher quality (h264 18 is visually lossless).
        gop: keyframe interval in frames; small means cheap random access.
        preset: encoder speed preset ("veryfast" for x264, a number 0-13 for svt-av1).
        encoder_threads: encoder threads (0 = the encoder's automatic count). 1 by default (ours):
            with automatic threads libx264's output for the same frames differed from run to run on
            a loaded machine (3 distinct streams in 60 encodes, measured here, even with the row
            padding zeroed), so a data set would not be reproducible byte for byte. Cost: at 224 px
            one thread encoded noise frames 0.7-0.9x as fast as automatic threads on 2 cores.
    """

    codec: str = "h264"
    pix_fmt: str = "yuv420p"
    crf: int = 18
    gop: int = 2
    preset: str | None = None
    encoder_threads: int = 1

    def __post_init__(self) -> None:
        if self.codec not in _ENCODERS:
            raise ValueError(f"VideoConfig.codec={self.codec!r}; expected one of {sorted(_ENCODERS)}")
        if self.pix_fmt not in _PIX_FMTS:
            raise ValueError(f"VideoConfig.pix_fmt={self.pix_fmt!r}; expected one of {_PIX_FMTS}")
        if not 0 <= self.crf <= 63:
            raise ValueError(f"VideoConfig.crf={self.crf}; expected 0..63")
        if self.gop < 1:
            raise ValueError(f"VideoConfig.gop={self.gop}; expected >= 1")
        if self.encoder_threads < 0:
            raise ValueError(f"VideoConfig.encoder_threads={self.encoder_threads}; expected >= 0 (0 = automatic)")

    @property
    def encoder(self) -> str:
        return _ENCODERS[self.codec]

    def options(self) -> dict[str, str]:
        preset = self.preset or ("veryfast" if self.codec == "h264" else "10")
        # bf=0: no B-frames, so pts == frame counter and there is no edit-list start offset.
        opts = {"crf": str(self.crf), "g": str(self.gop), "preset": preset}
        if self.codec == "h264":
            opts["bf"] = "0"
        return opts


def _zero_row_padding(frame) -> None:
    """Zero the bytes past each row's end in an 8-bit planar frame (its `line_size` exceeds the width).

    FFmpeg leaves that alignment padding uninitialized and libx264 reads it: the same frames encoded
    twice gave different streams (and decoded pixels 1-8 levels apart) from run to run. Zeroed, the
    same frames encode to the same bytes in a fresh process (tests/data/test_video.py; README: Videos
    for the rare difference seen in long-lived processes).
    """
    for plane in frame.planes:
        rows = np.frombuffer(plane, dtype=np.uint8).reshape(-1, plane.line_size)  # (rows, line_size), a view
        rows[:, plane.width :] = 0


class VideoFileWriter:
    """Appends episodes of one camera to one mp4 file (frames uint8 (T, H, W, 3))."""

    def __init__(self, path: Path, fps: int, height: int, width: int, config: VideoConfig) -> None:
        if config.pix_fmt == "yuv420p" and (height % 2 or width % 2):
            raise SchemaError(
                "yuv420p video needs even height and width (use VideoConfig(pix_fmt='yuv444p'))",
                file=path,
                value=(height, width),
            )
        self.path, self.fps, self.height, self.width, self.config = path, fps, height, width, config
        self.num_frames = 0
        self.bytes_written = 0
        self._container = None
        self._stream = None

    def _open(self) -> None:
        import av

        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._container = av.open(str(self.path), mode="w")
        stream = self._container.add_stream(self.config.encoder, rate=self.fps, options=self.config.options())
        stream.width, stream.height, stream.pix_fmt = self.width, self.height, self.config.pix_fmt
        stream.codec_context.thread_count = self.config.encoder_threads
        stream.time_base = Fraction(1, self.fps)
        self._stream = stream

    def append(self, frames: np.ndarray) -> tuple[float, float]:
        """Encode frames (T, H, W, 3) uint8; returns the episode's (from_timestamp, to_timestamp)."""
        import av

        if self._container is None:
            self._open()
        start = self.num_frames
        for image in frames:
            frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
            # explicit single-threaded conversion: swscale thread pools deadlock in forked children
            frame = frame.reformat(format=self.config.pix_fmt, threads=1)
            _zero_row_padding(frame)
            frame.pts = self.num_frames
            self._mux(self._stream.encode(frame))
            self.num_frames += 1
        return start / self.fps, self.num_frames / self.fps

    def _mux(self, packets) -> None:
        for packet in packets:
            self.bytes_written += packet.size
            self._container.mux(packet)

    def close(self) -> None:
        if self._container is not None:
            self._mux(self._stream.encode(None))
            self._container.close()
            self._container = None


def codec_roundtrip(frame: np.ndarray, config: VideoConfig = VideoConfig(), fps: int = 10) -> np.ndarray:
    """uint8 (H, W, 3) -> the same frame encoded and decoded as a data set stores its first frame (a keyframe):
    what a policy trained on decoded video would have seen of this raw frame."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="tau_roundtrip_") as tmp:
        path = Path(tmp) / "frame.mp4"
        writer = VideoFileWriter(path, fps, frame.shape[0], frame.shape[1], config)
        writer.append(frame[None])
        writer.close()
        reader = VideoFrameReader(path)
        try:
            return reader.read([0.0], fps)[0]  # (H, W, 3)
        finally:
            reader.close()


_OPEN_READERS: weakref.WeakSet[VideoFrameReader] = weakref.WeakSet()
_opened_since_collect = False  # a decoder was opened here since the last collection


def close_open_readers() -> int:
    """Close every decoder open in this process (they reopen lazily) and free them here.

    A PyAV container and its streams reference each other, so a closed (or dropped) container's codec
    contexts, which own the frame threads, are freed only by the garbage collector: collect now, so no
    decoder is left as garbage for a child's collector. The (full, costly) collection runs only if a
    decoder was opened since the last one. Returns how many decoders were open.
    """
    global _opened_since_collect
    readers = [r for r in list(_OPEN_READERS) if r._container is not None]
    for reader in readers:
        reader.close()
    if _opened_since_collect:
        gc.collect()
        _opened_since_collect = False
    return len(readers)


if hasattr(os, "register_at_fork"):  # POSIX: runs in the parent right before every os.fork()
    os.register_at_fork(before=close_open_readers)


class VideoFrameReader:
    """Lazily opened decoder for one video file; never pickle an open one (open per worker).

    Closed automatically before any fork of this process (module docstring), so a forked child
    (a DataLoader worker) never inherits an open decoder.
    """

    def __init__(self, path: str | Path, key: str | None = None) -> None:
        self.path = Path(path)
        self.key = key
        self._container = None
        self._stream = None

    def __getstate__(self):
        return {"path": self.path, "key": self.key, "_container": None, "_stream": None}

    def _open(self) -> None:
        import av

        if not self.path.is_file():
            raise CorruptFileError("video file missing", file=self.path, key=self.key)
        try:
            self._container = av.open(str(self.path))
            self._stream = self._container.streams.video[0]
        except (av.error.FFmpegError, IndexError) as err:
            raise CorruptFileError(f"cannot open video ({err})", file=self.path, key=self.key) from err
        self._stream.thread_type = "AUTO"
        global _opened_since_collect
        _opened_since_collect = True
        _OPEN_READERS.add(self)

    def probe(self) -> None:
        """Open the container and its first video stream, then close it: CorruptFileError if unreadable."""
        try:
            self._open()
        finally:
            self.close()

    def close(self) -> None:
        if self._container is not None:
            self._container.close()
            self._container = self._stream = None
        _OPEN_READERS.discard(self)

    def read(self, timestamps: Sequence[float], fps: float, episode: int | None = None) -> np.ndarray:
        """Frames at the given timestamps (seconds in this file) -> uint8 (N, H, W, 3)."""
        import av

        if self._container is None:
            self._open()
        wanted = np.asarray(timestamps, dtype=np.float64)  # (N,)
        order = np.argsort(wanted, kind="stable")
        out: list[np.ndarray | None] = [None] * len(wanted)
        tol = 0.5 / fps - 1e-9  # strictly less than half a period: the match is unique
        try:
            self._decode_into(wanted, order, out, tol, fps, episode)
        except av.error.FFmpegError as err:
            raise CorruptFileError(
                f"cannot decode video ({err})", file=self.path, key=self.key, episode=episode
            ) from err
        return np.stack(out)  # (N, H, W, 3)

    def _decode_into(self, wanted, order, out, tol, fps, episode) -> None:
        i = 0
        while i < len(order):
            target = wanted[order[i]]
            self._container.seek(
                max(int((target - tol) / self._stream.time_base), 0),
                stream=self._stream,
                backward=True,
                any_frame=False,
            )
            i = self._decode_run(wanted, order, out, i, tol, fps, episode)

    def _decode_run(self, wanted, order, out, i, tol, fps, episode) -> int:
        """Decode forward from the current seek point, filling wanted frames; returns next i."""
        for frame in self._container.decode(self._stream):
            if frame.pts is None:
                continue
            t = float(frame.pts * self._stream.time_base)
            if t > wanted[order[i]] + tol:
                raise TimestampError(
                    "no decoded frame within half a frame period of the wanted timestamp",
                    file=self.path,
                    key=self.key,
                    episode=episode,
                    value=f"wanted {wanted[order[i]]:.4f}s, next decoded {t:.4f}s",
                    expected=f"|pts - timestamp| <= {0.5 / fps:.4f}s",
                )
            if abs(t - wanted[order[i]]) <= tol:
                image = frame.to_ndarray(format="rgb24", threads=1)  # sws thread pools deadlock after fork
                while i < len(order) and abs(t - wanted[order[i]]) <= tol:
                    out[order[i]] = image
                    i += 1
                if i == len(order):
                    return i
                if wanted[order[i]] - t > 4.0:  # far ahead: seeking beats decoding through
                    return i
        raise TimestampError(
            "video ended before the wanted timestamp",
            file=self.path,
            key=self.key,
            episode=episode,
            value=f"wanted {wanted[order[i]]:.4f}s",
        )
