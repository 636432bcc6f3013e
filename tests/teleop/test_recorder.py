"""Recorders: streaming raw files, timestamps, drops (seq gaps, injected, skipped ticks), rejections."""

from __future__ import annotations

import time

import numpy as np
import pytest

from datamodules.raw import list_episodes
from tau.teleop.clock import RateClock
from tau.teleop.recorder import StreamRecorder
from tau.teleop.streams import DropInjector, PolledSource, QueueSource
from tau.teleop.writers import NpyAppender, Take, npy_header, reserved_header_size


def test_npy_appender_writes_a_standard_file_with_bounded_memory(tmp_path):
    path = tmp_path / "t.npy"
    w = NpyAppender(path, np.float16, (3, 4, 5))
    rows = [np.full((3, 4, 5), i, np.float32) for i in range(7)]
    for r in rows:
        w.append(r)
    w.close()
    back = np.load(path)
    assert back.dtype == np.float16 and back.shape == (7, 3, 4, 5)
    np.testing.assert_array_equal(back, np.stack(rows).astype(np.float16))
    assert np.load(path, mmap_mode="r").shape == (7, 3, 4, 5)
    with pytest.raises(FileExistsError):
        NpyAppender(path, np.float16, (3, 4, 5))  # never overwrites
    with pytest.raises(ValueError, match="row shape"):
        NpyAppender(tmp_path / "u.npy", np.float32, (2,)).append(np.zeros(3))


def test_npy_header_has_a_fixed_aligned_size_whatever_the_count():
    size = reserved_header_size(np.dtype(np.float32), (8,))
    assert size % 64 == 0
    assert len(npy_header(np.dtype(np.float32), (0, 8), size)) == size
    assert len(npy_header(np.dtype(np.float32), (10**15, 8), size)) == size


def test_take_commit_renames_and_discard_leaves_nothing(tmp_path):
    (tmp_path / "episode_0000").mkdir()
    with pytest.raises(FileExistsError):
        Take(tmp_path, "episode_0000", 0)  # an existing episode is never written into
    take = Take(tmp_path, "episode_0001", 0)
    (take.dir / "meta.json").write_text("{}")
    assert [p.name for p in list_episodes(tmp_path)] == ["episode_0000"]  # the hidden take is invisible
    take.commit()
    assert (tmp_path / "episode_0001" / "meta.json").exists() and not take.dir.exists()
    other = Take(tmp_path, "episode_0002", 1)
    (other.dir / "x.npy").write_bytes(b"1")
    other.discard()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode_0000", "episode_0001"]


def test_take_commit_never_replaces_an_entry_that_appeared_during_the_take(tmp_path):
    take = Take(tmp_path, "episode_0000", 0)
    (take.dir / "meta.json").write_text("{}")
    (tmp_path / "episode_0000").mkdir()  # empty: os.rename would silently replace it
    with pytest.raises(FileExistsError, match="appeared during the take; kept the take at"):
        take.commit()
    assert (take.dir / "meta.json").is_file() and (tmp_path / "episode_0000").is_dir()
    assert list((tmp_path / "episode_0000").iterdir()) == []


def test_rate_clock_keeps_an_absolute_schedule_and_reports_skipped_ticks():
    clock = RateClock(100.0)
    clock.wait()
    t0 = clock.t0
    for _ in range(5):
        clock.wait()
    assert time.monotonic() - t0 == pytest.approx(0.05, abs=0.03)
    time.sleep(0.055)  # the loop body overran five ticks
    assert clock.wait() >= 4


def push_frames(source: QueueSource, n: int, t0: float, rate: float, value_fn, skip=()):
    for i in range(n):
        source.seq += i in skip  # the device numbered a frame that never arrived
        if i in skip:
            continue
        source.push(value_fn(i), t0 + i / rate)


def run_recorder(source, frames_fn, tmp_path, t_start):
    rec = StreamRecorder(source)
    rec.begin(tmp_path, t_start)
    rec.start()
    frames_fn()
    deadline = time.monotonic() + 3
    while source.queue and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)
    stats = rec.end()
    rec.stop()
    return rec, stats


def test_recorder_writes_frames_inside_the_take_and_counts_seq_gaps(tmp_path):
    src = QueueSource("robot/joint_state", "joints", 100)
    t0 = 1000.0
    rec, stats = run_recorder(
        src,
        lambda: push_frames(src, 50, t0, 100, lambda i: np.full(8, i, np.float32), skip={20, 21, 35}),
        tmp_path,
        t0 + 0.1,
    )
    values = np.load(tmp_path / "robot/joint_state.npy")
    ts = np.load(tmp_path / "robot/joint_state.timestamps.npy")
    kept = [i for i in range(10, 50) if i not in (20, 21, 35)]  # frames before t_start are not part of the take
    np.testing.assert_array_equal(values[:, 0], kept)
    np.testing.assert_allclose(ts, [t0 + i / 100 for i in kept])
    assert ts.dtype == np.float64 and np.all(np.diff(ts) > 0)
    assert stats.frames == len(kept) and stats.drops == 3 and rec.drops_total == 3
    assert stats.rate_hz == pytest.approx((len(kept) - 1) / (ts[-1] - ts[0]))


def test_recorder_rejects_nonfinite_changed_shape_and_stale_timestamps(tmp_path):
    src = QueueSource("tactile/left", "tactile", 40)

    def frames():
        src.push(np.zeros((3, 4, 5), np.float32), 10.0)
        src.push(np.full((3, 4, 5), np.nan, np.float32), 10.025)
        src.push(np.zeros((3, 4, 6), np.float32), 10.05)
        src.push(np.zeros((3, 4, 5), np.float32), 10.0)  # not after the last written frame
        src.push(np.ones((3, 4, 5), np.float32), 10.1)

    _, stats = run_recorder(src, frames, tmp_path, 0.0)
    assert stats.frames == 2 and stats.rejected == 3
    assert "non-finite" in stats.reasons[0] and "differs" in stats.reasons[1] and "not after" in stats.reasons[2]
    maps = np.load(tmp_path / "tactile/left.npy")
    assert maps.dtype == np.float16 and maps.shape == (2, 3, 4, 5)


def test_drop_injection_and_skipped_poll_ticks_are_counted(tmp_path):
    class SlowSampler:
        def __init__(self):
            self.n = 0

        def open(self):
            pass

        def close(self):
            pass

        def sample(self):
            self.n += 1
            if self.n == 10:
                time.sleep(0.12)  # the device stalls: ticks of the 50 Hz schedule are missed
            return time.monotonic(), np.zeros(8, np.float32)

    inner = PolledSource("robot/joint_state", "joints", 50, SlowSampler())
    src = DropInjector(inner, drop=lambda f: f.seq in (30, 31, 32, 33))
    rec = StreamRecorder(src)
    rec.begin(tmp_path, 0.0)
    rec.start()
    time.sleep(1.2)
    stats = rec.end()
    rec.stop()
    assert src.injected == 4
    assert stats.drops >= 4 + 4  # 4 injected + >= 4 ticks skipped during the 0.12 s stall
    ts = np.load(tmp_path / "robot/joint_state.timestamps.npy")
    assert len(ts) == stats.frames and np.all(np.diff(ts) > 0)
    assert np.diff(ts).max() >= 0.1  # the stall shows in the timestamps the converter aligns
