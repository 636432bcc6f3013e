"""Camera videos are reproducible byte for byte: the same frames give the same mp4."""

import hashlib

import av
import numpy as np

from datamodules.testing import tiny_image
from datamodules.video import VideoConfig, VideoFileWriter, _zero_row_padding


def test_row_padding_is_zeroed_and_the_image_kept():
    img = tiny_image(1, 3, 2, (32, 32))
    frame = av.VideoFrame.from_ndarray(img, format="rgb24").reformat(format="yuv420p", threads=1)
    assert frame.planes[0].line_size > frame.planes[0].width  # FFmpeg pads rows (here 64 bytes for 32)
    for plane in frame.planes:  # what FFmpeg may leave there: anything
        np.frombuffer(plane, dtype=np.uint8).reshape(-1, plane.line_size)[:, plane.width :] = 255
    visible = frame.to_ndarray().copy()
    _zero_row_padding(frame)
    for plane in frame.planes:
        assert not np.frombuffer(plane, dtype=np.uint8).reshape(-1, plane.line_size)[:, plane.width :].any()
    np.testing.assert_array_equal(frame.to_ndarray(), visible)


def test_the_same_frames_encode_to_the_same_bytes(tmp_path):
    """Uninitialized row padding and frame threads made libx264's output vary from run to run."""
    frames = [tiny_image(ep, t, 2, (32, 32)) for ep, n in enumerate((12, 9, 15)) for t in range(n)]
    digests = set()
    for run in range(6):
        path = tmp_path / f"{run}.mp4"
        writer = VideoFileWriter(path, 10, 32, 32, VideoConfig())
        for img in frames:
            writer.append(img[None])
        writer.close()
        digests.add(hashlib.sha256(path.read_bytes()).hexdigest())
    assert len(digests) == 1
