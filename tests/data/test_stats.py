"""Streaming statistics against numpy references; tactile scales (per channel and shared shear); Normalizer."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import torch

from datamodules.errors import StatsMismatchError, TimestampError
from datamodules.format import LeRobotDataset
from datamodules.stats import Normalizer, StatsConfig, compute_stats, tactile_change_norm

TACT = ("observation.tactile.left", "observation.tactile.right")


def _all(ds, key):
    return np.concatenate([ds.episode_frames(e, [key])[key] for e in range(ds.num_episodes)]).astype(np.float64)


def test_state_action_stats_match_numpy(tiny_root):
    ds = LeRobotDataset(tiny_root)
    for key in ("observation.state", "action"):
        ref = _all(ds, key)  # (N, 8)
        got = {k: np.asarray(v) for k, v in ds.stats[key].items()}
        np.testing.assert_allclose(got["mean"], ref.mean(0), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(got["std"], ref.std(0), rtol=1e-6, atol=1e-9)
        np.testing.assert_array_equal(got["min"], ref.min(0))
        np.testing.assert_array_equal(got["max"], ref.max(0))
        bin_width = (ref.max(0) - ref.min(0)) / StatsConfig.num_bins
        for name, q in (("q01", 0.01), ("q10", 0.1), ("q50", 0.5), ("q90", 0.9), ("q99", 0.99)):
            # histogram quantile vs numpy: within a bin plus the gap between order statistics
            gap = np.abs(np.diff(np.sort(ref, 0), axis=0)).max(0)
            assert (np.abs(got[name] - np.quantile(ref, q, axis=0)) <= bin_width + gap).all(), (key, name)
        assert got["count"].tolist() == [len(ref)]


def test_quantiles_on_continuous_data_are_tight():
    from datamodules.stats import _LinearHist

    x = np.random.default_rng(0).normal(size=(20000, 2)) * [1.0, 5.0] + [3.0, -1.0]
    hist = _LinearHist(x.min(0), x.max(0), 4096)
    for chunk in np.array_split(x, 7):  # streamed in pieces
        hist.add(chunk)
    for q in (0.01, 0.5, 0.99):
        np.testing.assert_allclose(
            hist.quantile(q), np.quantile(x, q, axis=0), atol=3 * (x.max(0) - x.min(0)).max() / 4096
        )


def test_tactile_scales_match_numpy_contact_reference(tiny_root):
    ds = LeRobotDataset(tiny_root)
    maps = np.concatenate([_all(ds, k) for k in TACT])  # (2N, 3, H, W) pooled over L/R
    contact = maps[:, 0] > StatsConfig.contact_threshold
    ref = [np.quantile(maps[:, 0][contact], 0.99)] + [np.quantile(np.abs(maps[:, c][contact]), 0.99) for c in (1, 2)]
    np.testing.assert_allclose(ds.tau_stats["tactile_scale"], ref, rtol=0.02)
    magnitude = np.sqrt(maps[:, 1] ** 2 + maps[:, 2] ** 2)[contact]  # the 2-channel shear map as one unit
    shared = [ref[0], *[np.quantile(magnitude, 0.99)] * 2]
    np.testing.assert_allclose(ds.tau_stats["tactile_scale_shared_shear"], shared, rtol=0.02)
    assert ds.tau_stats["contact_pixels"] == int(contact.sum())
    assert np.shape(ds.stats[TACT[0]]["q99"]) == (3, 1, 1)


def test_tactile_change_norm_numpy_torch_and_resolution_independent():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(4, 3, 6, 8)), rng.normal(size=(4, 3, 6, 8))
    ref = np.sqrt(((a - b) ** 2).reshape(4, -1).mean(1))
    np.testing.assert_allclose(tactile_change_norm(a, b), ref)
    np.testing.assert_allclose(tactile_change_norm(torch.tensor(a), torch.tensor(b)).numpy(), ref, rtol=1e-5)

    def up(x):
        return x.repeat(2, axis=-1).repeat(2, axis=-2)  # same map at twice the resolution

    np.testing.assert_allclose(tactile_change_norm(up(a), up(b)), ref)


def test_normalizer_formula_round_trip_and_dims(tiny_root):
    stats = LeRobotDataset(tiny_root).stats
    norm = Normalizer(stats)
    q01, q99 = np.asarray(stats["action"]["q01"]), np.asarray(stats["action"]["q99"])
    x = np.random.default_rng(1).normal(size=(5, 8)).astype(np.float32)
    np.testing.assert_allclose(
        norm.normalize("action", x), (x - q01) / (q99 - q01 + 1e-6) * 2 - 1, rtol=1e-5, atol=1e-6
    )
    xt = torch.tensor(x)
    torch.testing.assert_close(norm.unnormalize("action", norm.normalize("action", xt)), xt, rtol=1e-5, atol=1e-5)
    again = Normalizer.from_dict(json.loads(json.dumps(norm.to_dict())))  # what a checkpoint carries
    np.testing.assert_allclose(again.normalize("observation.state", x), norm.normalize("observation.state", x))
    with pytest.raises(StatsMismatchError, match=r"observation.state.*data dim 7.*stats dim 8"):
        norm.normalize("observation.state", np.zeros((2, 7), np.float32))


def test_compute_stats_is_streaming_and_recomputable(tiny_root):
    """Chunks of 3 rows (every episode read in several pieces) give the stats of whole-episode reads."""
    ds = LeRobotDataset(tiny_root)
    row_bytes = 8 * (8 + 8 + 2 * 3 * 8 * 10 + 4)  # float64 units of state, action, tactile, scalars
    stats, tau = compute_stats(ds, StatsConfig(chunk_mb=3 * row_bytes / 1e6))
    for key in ("observation.state", "action", *TACT):
        for name in ("min", "max", "q01", "q50", "q99"):
            np.testing.assert_allclose(stats[key][name], ds.stats[key][name], err_msg=f"{key}/{name}")
        np.testing.assert_allclose(stats[key]["mean"], ds.stats[key]["mean"], rtol=1e-9)
    assert tau["tactile_scale"] == pytest.approx(ds.tau_stats["tactile_scale"])
    assert tau["tactile_scale_shared_shear"] == pytest.approx(ds.tau_stats["tactile_scale_shared_shear"])
    assert "cbar_per_offset" not in tau  # c̄ depends on the model's resolution: each run computes it


def test_episode_chunks_cover_the_episode_and_keep_validating(tiny_copy):
    ds = LeRobotDataset(tiny_copy)
    chunks = list(ds.episode_chunks(2, ["observation.state"], max_rows=4))
    assert [start for start, _ in chunks] == [0, 4, 8, 12]
    got = np.concatenate([c["observation.state"] for _, c in chunks])
    np.testing.assert_array_equal(got, ds.episode_frames(2, ["observation.state"])["observation.state"])
    path = tiny_copy / "data/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    ts = table.column("timestamp").to_numpy().copy()
    ts[21 + 4] = ts[21 + 3]  # episode 2 starts at row 21: frame 4 repeats frame 3, across a chunk boundary
    pq.write_table(table.set_column(table.schema.get_field_index("timestamp"), "timestamp", pa.array(ts)), path)
    with pytest.raises(TimestampError, match=r"episode=2 \| frame=4"):
        list(LeRobotDataset(tiny_copy).episode_chunks(2, ["observation.state"], max_rows=4))


def _write_tactile_episode(root, frames: int, hw: tuple[int, int]) -> int:
    """One episode of large tactile maps through the writer and its finalize statistics pass (chunks of
    3 rows, row groups of ~1 MB); returns tracemalloc's peak over the whole write."""
    import tracemalloc

    from datamodules.format import DatasetWriter, WriterConfig, tau_features
    from datamodules.stats import StatsMetaWriter

    rng = np.random.default_rng(0)
    base = rng.uniform(-0.5, 1.0, size=(3, *hw)).astype(np.float16)  # normal < 0 somewhere: no contact there
    features = tau_features({"front": (16, 16)}, tactile_shape=(3, *hw), stage=False)
    tracemalloc.start()
    try:
        writer = DatasetWriter.create(
            root,
            fps=10,
            features=features,
            config=WriterConfig(flush_mb=1.0, episode_stats_mb=1.0),
            meta_writer=StatsMetaWriter(StatsConfig(chunk_mb=2.0)),
        )
        for t in range(frames):
            maps = np.roll(base, t, axis=-1) * np.float16(1 + t % 7)  # (3, H, W), changing frame to frame
            frame = {TACT[0]: maps, TACT[1]: -maps, "observation.state": np.full(8, t, np.float32)}
            frame.update(
                {"action": np.full(8, -t, np.float32), "observation.images.front": np.zeros((16, 16, 3), np.uint8)}
            )
            writer.add_frame(frame, task="press")
        writer.save_episode()
        writer.finalize()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_writer_memory_with_large_tactile_maps_does_not_grow_with_episode_length(tmp_path):
    """The writer's per-episode stats and the finalize statistics pass (stats.json, tau_stats.json) read
    the tactile columns in bounded chunks: a 4x longer episode of 3x96x128 maps needs about the same
    memory. A pass that read an episode's tactile columns whole (float64 units, ~0.6 MB per frame for
    the two sensors) would add ~100 MB here."""
    hw = (96, 128)
    _write_tactile_episode(tmp_path / "warmup", 30, hw)  # imports and caches outside the comparison
    short = _write_tactile_episode(tmp_path / "short", 60, hw)
    long = _write_tactile_episode(tmp_path / "long", 240, hw)
    long_tactile_bytes = 240 * 2 * 3 * hw[0] * hw[1] * 2  # the long episode's float16 maps, both sensors
    assert long - short < 0.1 * long_tactile_bytes, (short, long)
    assert long < 0.75 * long_tactile_bytes, long  # a whole-episode float64 read alone is 4x these bytes
    ds = LeRobotDataset(tmp_path / "long")
    assert ds.num_frames == 240 and ds.tau_stats["contact_pixels"] > 0
    assert ds.stats[TACT[0]]["count"] == [240]
