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


def test_a_roundtripped_frame_is_what_a_data_set_stores_as_its_first_frame(tmp_path):
    """eval.py codec_roundtrip=true: the policy sees a raw render as its decoded training frames looked."""
    from datamodules.video import VideoFrameReader, codec_roundtrip

    frames = np.stack([tiny_image(0, t, 2, (32, 32)) for t in range(4)])  # (T, H, W, 3)
    writer = VideoFileWriter(tmp_path / "ep.mp4", 10, 32, 32, VideoConfig())
    writer.append(frames)
    writer.close()
    stored = VideoFrameReader(tmp_path / "ep.mp4").read([0.0], 10)[0]
    out = codec_roundtrip(frames[0])
    assert out.dtype == np.uint8 and out.shape == frames[0].shape
    np.testing.assert_array_equal(out, stored)  # the keyframe a data set decodes, bit for bit
    assert not np.array_equal(out, frames[0])  # lossy (yuv420p halves the chroma), yet close
    assert np.abs(out.astype(int) - frames[0].astype(int)).mean() < 10
