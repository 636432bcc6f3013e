"""Converter: end to end against brute-force alignment, bad inputs, idempotence, overwrite refusal."""

from __future__ import annotations

import json
import shutil
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from datamodules import convert as C
from datamodules.errors import (
    CorruptFileError,
    DataError,
    DatasetExistsError,
    EmptyEpisodeError,
    MissingStreamError,
    NonFiniteError,
    SchemaError,
    TimestampError,
)
from datamodules.format import LeRobotDataset
from tests.convert.rawgen import brute_force_alignment, camera_index, joint_values, make_episode

TASK = "insert the plug into the socket"


def run(raw: Path, out: Path, **kwargs) -> C.ConversionReport:
    return C.convert(C.ConvertConfig(raw_dir=raw, out_dir=out, task=kwargs.pop("task", TASK), progress=False, **kwargs))


@pytest.fixture
def raw(tmp_path) -> tuple[Path, dict]:
    root = tmp_path / "raw"
    clocks = {
        "ep_a": make_episode(
            root,
            "ep_a",
            seed=1,
            latency={"cameras/front": 0.03, "tactile/left": 0.01},
            starts={"cameras/front": 0.2},
            drop={"tactile/right": (20, 21, 22)},
        ),
        "ep_b": make_episode(root, "ep_b", seed=2, ends_early={"tactile/left": 0.5}),
    }
    return root, clocks


def test_end_to_end_matches_brute_force(raw, tmp_path):
    root, clocks = raw
    report = run(root, tmp_path / "out", max_gap_fraction=0.3)  # short episodes: one stale step is 6 %
    ds = LeRobotDataset(tmp_path / "out")
    assert ds.num_episodes == 2 and [e.status for e in report.episodes] == ["converted", "converted"]
    for ep, name in enumerate(("ep_a", "ep_b")):
        grid, index, gaps = brute_force_alignment(clocks[name]["events"], fps=10)
        frames = ds.episode_frames(ep)
        assert len(frames["action"]) == len(grid) == report.episodes[ep].frames_out
        for sensor in ("left", "right"):
            got = frames[f"observation.tactile.{sensor}"][:, 0, 0, 0].astype(int)
            np.testing.assert_array_equal(got, index[f"tactile/{sensor}"], err_msg=f"{name} {sensor}")
        np.testing.assert_array_equal(camera_index(frames["observation.images.front"]), index["cameras/front"])
        np.testing.assert_allclose(frames["observation.state"], joint_values(grid, 0.0), atol=2e-4)
        np.testing.assert_allclose(frames["action"], joint_values(grid, 0.5), atol=2e-4)
        assert report.episodes[ep].gaps == gaps
        assert ds.episodes[ep].task == TASK
    assert report.episodes[1].duration_s < report.episodes[0].duration_s  # tactile/left ended early


def test_rerun_is_byte_identical_and_refuses_without_overwrite(raw, tmp_path):
    root, _ = raw
    shutil.rmtree(root / "ep_a")  # keep it fast: one episode
    out = tmp_path / "out"
    run(root, out)
    before = {p.relative_to(out): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
    with pytest.raises(DatasetExistsError, match="--overwrite"):
        run(root, out)
    assert C.main(["--raw", str(root), "--out", str(out), "--task", TASK, "--no-progress"]) == 1
    run(root, out, overwrite=True)
    after = {p.relative_to(out): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()}
    assert before.keys() == after.keys()
    for rel in before:
        if rel.as_posix() == "meta/stats.json":
            assert_stats_equal_but_images_close(json.loads(before[rel]), json.loads(after[rel]))
        elif rel.suffix in (".parquet", ".json"):
            assert before[rel] == after[rel], rel


def assert_stats_equal_but_images_close(a: dict, b: dict) -> None:
    """stats.json of two writes of the same frames: equal, but the image statistics, which are computed on
    the decoded videos, only close (README: Videos)."""
    assert a.keys() == b.keys()
    for key in a:
        if key.startswith("observation.images."):
            for name in a[key]:
                np.testing.assert_allclose(a[key][name], b[key][name], atol=0.02, err_msg=f"{key} {name}")
        else:
            assert a[key] == b[key], key


def test_gap_over_threshold_rejects_with_reason(tmp_path):
    root = tmp_path / "raw"
    make_episode(root, "good", seed=3)
    make_episode(root, "holey", seed=4, drop={"cameras/front": range(5, 15)})
    report = run(root, tmp_path / "out")
    holey = report.episodes[1]
    assert holey.status == "rejected" and "cameras/front" in holey.reason and holey.gaps["cameras/front"] > 0
    assert LeRobotDataset(tmp_path / "out").num_episodes == 1


def test_task_annotations_take_precedence(tmp_path):
    root = tmp_path / "raw"
    for name in ("e0", "e1", "e2"):
        make_episode(root, name, seed=5, task="from meta")
    (root / "e0" / "episode.json").write_text(json.dumps({"task": "from episode.json"}))
    (root / "tasks.json").write_text(json.dumps({"e1": "from tasks.json"}))
    run(root, tmp_path / "out", task=None)
    ds = LeRobotDataset(tmp_path / "out")
    tasks = [ds.episodes[i].task for i in range(3)]
    assert tasks == ["from episode.json", "from tasks.json", "from meta"]


def test_missing_task_is_an_error(tmp_path):
    make_episode(tmp_path / "raw", "e0")
    with pytest.raises(SchemaError, match="no task"):
        run(tmp_path / "raw", tmp_path / "out", task=None)


# ----------------------------------------------------------------------------- bad inputs
def break_missing(ep: Path):
    (ep / "robot/leader_joints.npy").unlink()


def break_non_monotonic(ep: Path):
    ts = np.load(ep / "tactile/left.timestamps.npy")
    ts[10], ts[11] = ts[11], ts[10]
    np.save(ep / "tactile/left.timestamps.npy", ts)


def break_duplicated(ep: Path):
    ts = np.load(ep / "robot/joint_state.timestamps.npy")
    ts[5] = ts[4]
    np.save(ep / "robot/joint_state.timestamps.npy", ts)


def break_nan_tactile(ep: Path):
    maps = np.load(ep / "tactile/right.npy")
    maps[7, 1, 2, 3] = np.nan
    np.save(ep / "tactile/right.npy", maps)


def break_inf_state(ep: Path):
    values = np.load(ep / "robot/joint_state.npy")
    values[3, 2] = np.inf
    np.save(ep / "robot/joint_state.npy", values)


def break_tactile_shape(ep: Path):
    maps = np.load(ep / "tactile/left.npy")
    np.save(ep / "tactile/left.npy", maps[:, :, :4])
    np.save(ep / "tactile/right.npy", np.load(ep / "tactile/right.npy")[:, :, :4])


def break_state_width(ep: Path):
    np.save(ep / "robot/joint_state.npy", np.load(ep / "robot/joint_state.npy")[:, :7])


def break_float32_timestamps(ep: Path):
    np.save(ep / "tactile/left.timestamps.npy", np.load(ep / "tactile/left.timestamps.npy").astype(np.float32))


def break_unlisted_camera(ep: Path):
    shutil.copy(ep / "cameras/front.mp4", ep / "cameras/wrist.mp4")


def break_tactile_channels(ep: Path):
    for s in ("left", "right"):
        np.save(ep / f"tactile/{s}.npy", np.load(ep / f"tactile/{s}.npy")[:, :2])


def break_corrupt_npy(ep: Path):
    (ep / "tactile/left.npy").write_bytes(b"\x93NUMPY garbage")


def break_corrupt_video(ep: Path):
    data = (ep / "cameras/front.mp4").read_bytes()
    (ep / "cameras/front.mp4").write_bytes(data[: len(data) // 3])


def break_empty(ep: Path):
    np.save(ep / "robot/joint_state.timestamps.npy", np.zeros(0))
    np.save(ep / "robot/joint_state.npy", np.zeros((0, 8)))


def break_length(ep: Path):
    np.save(ep / "robot/leader_joints.npy", np.load(ep / "robot/leader_joints.npy")[:-1])


BAD = {
    "missing_stream": (break_missing, MissingStreamError, "robot/leader_joints"),
    "non_monotonic": (break_non_monotonic, TimestampError, "non-monotonic"),
    "duplicated": (break_duplicated, TimestampError, "duplicated"),
    "nan_tactile": (break_nan_tactile, NonFiniteError, "tactile/right"),
    "inf_state": (break_inf_state, NonFiniteError, "robot/joint_state"),
    "shape_between_episodes": (break_tactile_shape, SchemaError, "differs from the other episodes"),
    "state_width": (break_state_width, SchemaError, "robot/joint_state"),
    "float32_timestamps": (break_float32_timestamps, SchemaError, "float64"),
    "unlisted_camera": (break_unlisted_camera, SchemaError, "cameras/wrist.mp4 is not listed"),
    "tactile_channels": (break_tactile_channels, SchemaError, "(N, 3, H, W)"),
    "corrupt_npy": (break_corrupt_npy, CorruptFileError, "tactile/left.npy"),
    "corrupt_video": (break_corrupt_video, DataError, "front.mp4"),
    "empty": (break_empty, EmptyEpisodeError, "robot/joint_state"),
    "length_mismatch": (break_length, SchemaError, "sample count"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_input_aborts_and_writes_nothing(case, tmp_path):
    breaker, error, needle = BAD[case]
    root = tmp_path / "raw"
    make_episode(root, "ep_0", seed=6)
    make_episode(root, "ep_1", seed=7)
    breaker(root / "ep_1")
    with pytest.raises(error) as info:
        run(root, tmp_path / "out")
    assert needle in str(info.value) and "ep_1" in str(info.value)
    assert not (tmp_path / "out").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["raw"]  # no temp dir left behind


@pytest.mark.parametrize("case", ["nan_tactile", "corrupt_video", "shape_between_episodes"])
def test_skip_bad_lists_skipped_episode(case, tmp_path):
    breaker, _, needle = BAD[case]
    root = tmp_path / "raw"
    make_episode(root, "ep_0", seed=6)
    make_episode(root, "ep_1", seed=7)
    breaker(root / "ep_1")
    report = run(root, tmp_path / "out", skip_bad=True)
    assert [e.status for e in report.episodes] == ["converted", "skipped"]
    assert needle in report.episodes[1].reason
    assert LeRobotDataset(tmp_path / "out").num_episodes == 1
    text = C.summary_table(report)
    assert text.row_count == 2


def test_directory_without_meta_is_reported(tmp_path):
    root = tmp_path / "raw"
    make_episode(root, "ep_0")
    (root / "stray").mkdir()
    with pytest.raises(MissingStreamError, match="meta.json"):
        run(root, tmp_path / "out")


def test_config_validation():
    with pytest.raises(ValueError, match="fps"):
        C.ConvertConfig(raw_dir=Path("a"), out_dir=Path("b"), fps=0)
    with pytest.raises(ValueError, match="image_size"):
        C.ConvertConfig(raw_dir=Path("a"), out_dir=Path("b"), image_size=(16, 16))
    with pytest.raises(ValueError, match="image_size"):
        C.ConvertConfig(raw_dir=Path("a"), out_dir=Path("b"), image_size=15)


# ----------------------------------------------------------------------------- schema of every episode
def test_first_episode_is_checked_against_the_documented_schema(tmp_path):
    """A 7-wide state in the first episode is that episode's error; --skip-bad drops it, not the good ones."""
    root = tmp_path / "raw"
    make_episode(root, "ep_0", seed=1, state_dim=7)
    make_episode(root, "ep_1", seed=2)
    make_episode(root, "ep_2", seed=3)
    with pytest.raises(SchemaError) as info:
        run(root, tmp_path / "out")
    assert info.value.key == "robot/joint_state" and Path(info.value.file).parent.parent.name == "ep_0"
    assert "(N, 8)" in str(info.value)
    report = run(root, tmp_path / "out", skip_bad=True)
    assert [e.status for e in report.episodes] == ["skipped", "converted", "converted"]
    assert "robot/joint_state" in report.episodes[0].reason
    ds = LeRobotDataset(tmp_path / "out")
    assert ds.num_episodes == 2 and ds.features["observation.state"]["shape"] == [8]


def test_free_schema_follows_the_majority_not_the_first_episode(tmp_path):
    root = tmp_path / "raw"
    make_episode(root, "ep_0", seed=1, tactile_hw=(4, 8))
    make_episode(root, "ep_1", seed=2)
    make_episode(root, "ep_2", seed=3)
    with pytest.raises(SchemaError, match="ep_0.*differs from the other episodes") as info:
        run(root, tmp_path / "out")
    assert info.value.value == (3, 4, 8) and info.value.expected == (3, 8, 8)
    report = run(root, tmp_path / "out", skip_bad=True)
    assert [e.status for e in report.episodes] == ["skipped", "converted", "converted"]
    assert LeRobotDataset(tmp_path / "out").features["observation.tactile.left"]["shape"] == [3, 8, 8]


@pytest.mark.parametrize(
    "key, value, needle",
    [
        ("cameras", "front", "must be a list of names"),
        ("tactile", "left", "must be a list of names"),
        ("cameras", ["front", "front"], "twice"),
        ("cameras", {"front": 1}, "must be a list of names"),
        ("latency_s", {"cameras/front": "0.03"}, "finite number"),
        ("latency_s", {"cameras/front": True}, "finite number"),
        ("latency_s", {"cameras/back": 0.03}, "unknown streams"),
        ("latency_s", [0.03], "must be an object"),
        ("nominal_hz", {"cameras/front": 0}, "positive"),
        ("robot_type", 3, "non-empty string"),
        ("task", "", "non-empty string"),
        ("format_version", 2, "format_version"),
        ("colour", "red", "unknown or missing"),
    ],
)
def test_meta_json_types_are_validated(tmp_path, key, value, needle):
    root = tmp_path / "raw"
    make_episode(root, "ep_0")
    path = root / "ep_0" / "meta.json"
    meta = json.loads(path.read_text())
    meta[key] = value
    path.write_text(json.dumps(meta))
    with pytest.raises(SchemaError) as info:
        run(root, tmp_path / "out")
    assert needle in str(info.value) and info.value.file == str(path) and info.value.key.startswith(key)


# ----------------------------------------------------------------------------- tactile dtypes
def test_fp16_and_fp32_tactile_episodes_mix(tmp_path):
    root = tmp_path / "raw"
    clocks = {
        "ep_0": make_episode(root, "ep_0", seed=1),
        "ep_1": make_episode(root, "ep_1", seed=2, tactile_dtype=np.float32),
    }
    run(root, tmp_path / "out", max_gap_fraction=0.3)
    ds = LeRobotDataset(tmp_path / "out")
    assert ds.num_episodes == 2
    for ep, name in enumerate(clocks):
        _, index, _ = brute_force_alignment(clocks[name]["events"], fps=10)
        maps = ds.episode_frames(ep)["observation.tactile.right"]
        assert maps.dtype == np.float16
        np.testing.assert_array_equal(maps[:, 2, 3, 4].astype(int), index["tactile/right"], err_msg=name)


def test_tactile_value_overflowing_fp16_names_episode_and_stream(tmp_path):
    root = tmp_path / "raw"
    make_episode(root, "ep_0", seed=1)
    make_episode(root, "ep_1", seed=2, tactile_dtype=np.float32)
    maps = np.load(root / "ep_1/tactile/right.npy")
    maps[9, 1, 0, 0] = 7.0e4  # > 65504, the largest float16
    np.save(root / "ep_1/tactile/right.npy", maps)
    with pytest.raises(NonFiniteError) as info:
        run(root, tmp_path / "out")
    assert "ep_1" in str(info.value) and info.value.key == "tactile/right" and info.value.frame == 9
    assert "float16" in str(info.value) and "65504" in str(info.value) and "value=70000.0" in str(info.value)
    assert not (tmp_path / "out").exists()


# ----------------------------------------------------------------------------- streaming
def peak_traced_bytes(raw: Path, out: Path) -> int:
    tracemalloc.start()
    try:
        run(raw, out)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_memory_does_not_grow_with_episode_length(tmp_path):
    """Frames are streamed (decoded in grid order, spooled by the writer): a 4x longer episode needs
    about the same memory. Before, every used frame was held decoded, stacked, and buffered again."""
    hw = (192, 256)
    make_episode(tmp_path / "short", "ep", duration=2.0, camera_hw=hw)
    make_episode(tmp_path / "long", "ep", duration=8.0, camera_hw=hw)
    peak_traced_bytes(tmp_path / "short", tmp_path / "warmup")  # imports and caches outside the comparison
    short = peak_traced_bytes(tmp_path / "short", tmp_path / "out_short")
    long = peak_traced_bytes(tmp_path / "long", tmp_path / "out_long")
    long_camera_bytes = 8.0 * 15 * hw[0] * hw[1] * 3  # the long episode's recorded camera frames
    assert long - short < 0.1 * long_camera_bytes, (short, long)
    assert LeRobotDataset(tmp_path / "out_long").num_frames > 3.5 * LeRobotDataset(tmp_path / "out_short").num_frames


# ----------------------------------------------------------------------------- provenance
def test_provenance_links_episode_index_to_raw_episode(raw, tmp_path):
    root, clocks = raw
    make_episode(root, "ep_c", seed=9, drop={"cameras/front": range(5, 15)})  # rejected
    report = run(root, tmp_path / "out", max_gap_fraction=0.3)
    prov = json.loads((tmp_path / "out" / C.PROVENANCE).read_text())
    assert [(e["episode_index"], e["raw_episode"]) for e in prov["episodes"]] == [(0, "ep_a"), (1, "ep_b")]
    for entry in prov["episodes"]:
        grid, _, _ = brute_force_alignment(clocks[entry["raw_episode"]]["events"], fps=10)
        assert entry["grid_start_s"] == pytest.approx(grid[0], abs=1e-9) and entry["length"] == len(grid)
        host = clocks[entry["raw_episode"]]["host"]
        assert entry["host_start_s"] == min(float(t[0]) for t in host.values())
        assert entry["streams"]["tactile/right"]["frames_in"] == len(host["tactile/right"])
    assert [(e["raw_episode"], e["status"]) for e in prov["not_converted"]] == [("ep_c", "rejected")]
    assert "cameras/front" in prov["not_converted"][0]["reason"]
    assert prov["options"]["fps"] == 10 and report.episodes[2].status == "rejected"
    ds = LeRobotDataset(tmp_path / "out")  # the LeRobot layout is unchanged by the extra meta file
    assert ds.num_episodes == 2


# ----------------------------------------------------------------------------- report, --strict, exit codes
def test_summary_line_and_strict_exit_codes(tmp_path, capsys):
    root = tmp_path / "raw"
    make_episode(root, "good", seed=3)
    make_episode(root, "holey", seed=4, drop={"cameras/front": range(5, 15)})
    args = ["--raw", str(root), "--task", TASK, "--no-progress"]
    assert C.main([*args, "--out", str(tmp_path / "a")]) == C.EXIT_OK
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-2].startswith("1 converted, 1 rejected, 0 skipped of 2 episodes; ")
    assert lines[-1].startswith("  rejected holey: stream 'cameras/front'")
    assert C.main([*args, "--out", str(tmp_path / "b"), "--strict"]) == C.EXIT_STRICT
    assert "--strict failed, nothing written: rejected holey" in capsys.readouterr().out
    assert not (tmp_path / "b").exists() and sorted(p.name for p in tmp_path.iterdir()) == ["a", "raw"]
    shutil.rmtree(root / "holey")
    assert C.main([*args, "--out", str(tmp_path / "c"), "--strict"]) == C.EXIT_OK


def test_strict_fails_on_gap_filled_steps_and_skipped_episodes(tmp_path, capsys):
    root = tmp_path / "raw"
    make_episode(root, "ep_0", seed=3, drop={"tactile/left": range(20, 26)})  # a few gap-filled steps, kept
    args = ["--raw", str(root), "--task", TASK, "--no-progress", "--max-gap-fraction", "0.5"]
    assert C.main([*args, "--out", str(tmp_path / "a"), "--strict"]) == C.EXIT_STRICT
    assert "ep_0 tactile/left" in capsys.readouterr().out
    assert C.main([*args, "--out", str(tmp_path / "b"), "--strict", "--strict-max-gap-fraction", "0.5"]) == 0
    make_episode(root, "ep_1", seed=4)
    break_nan_tactile(root / "ep_1")
    assert C.main([*args, "--out", str(tmp_path / "c"), "--skip-bad", "--strict-max-gap-fraction", "0.5"]) == 0
    assert "\n  skipped ep_1: episode 'ep_1': non-finite value" in capsys.readouterr().out
    strict = ["--strict", "--strict-max-gap-fraction", "0.5", "--skip-bad"]
    assert C.main([*args, "--out", str(tmp_path / "d"), *strict]) == C.EXIT_STRICT
    assert not (tmp_path / "d").exists()
    with pytest.raises(SystemExit) as info:
        C.main([*args, "--out", str(tmp_path / "e"), "--bogus"])
    assert info.value.code == C.EXIT_USAGE


# ----------------------------------------------------------------------------- plain error values
def test_error_values_print_plainly():
    err = DataError("x", value=(np.int64(3), np.float64(5000.34)), expected=np.float32(0.1), frame=np.int64(2))
    assert str(err) == "x | frame=2 | value=(3, 5000.34) | expected=0.1"
    err = DataError("x", value={"a": np.array([1.5, 2.0], np.float32)}, expected=np.dtype("float16"))
    assert str(err) == "x | value={'a': [1.5, 2.0]} | expected='float16'"


def test_converter_errors_carry_no_numpy_reprs(tmp_path):
    root = tmp_path / "raw"
    make_episode(root, "ep_0", seed=6)
    make_episode(root, "ep_1", seed=7)
    break_duplicated(root / "ep_1")
    with pytest.raises(TimestampError) as info:
        run(root, tmp_path / "out")
    assert "np." not in str(info.value) and "duplicated timestamp 100" in str(info.value)
    break_duplicated(root / "ep_0")
    shutil.rmtree(root / "ep_1")
    make_episode(root, "ep_1", seed=7)
    break_nan_tactile(root / "ep_1")
    np.save(root / "ep_0/robot/joint_state.timestamps.npy", np.load(root / "ep_1/robot/joint_state.timestamps.npy"))
    with pytest.raises(NonFiniteError) as info:
        run(root, tmp_path / "out")
    assert "np." not in str(info.value) and "value=nan" in str(info.value)


# ----------------------------------------------------------------------------- image size: padded, not stretched
def test_image_size_resizes_with_padding_as_the_policy(tmp_path):
    import torch

    from datamodules.transforms import resize_with_pad

    root = tmp_path / "raw"
    clocks = make_episode(root, "ep_0", seed=1, camera_hw=(32, 48))  # 2:3, like 480x640 turned 3:4
    run(root, tmp_path / "out", image_size=24)
    ds = LeRobotDataset(tmp_path / "out")
    assert ds.features["observation.images.front"]["shape"] == [24, 24, 3]
    images = ds.episode_frames(0)["observation.images.front"].astype(int)  # (T, 24, 24, 3)
    # 32x48 scaled by 0.5 -> 16x24, centred: 4 black rows above and below
    blue = images[..., 2]  # 128 inside the picture; lossy chroma bleeds a little into the pad
    assert blue[:, :3].max() < 40 and blue[:, -3:].max() < 40 and blue[:, 6:18].min() > 110
    _, index, _ = brute_force_alignment(clocks["events"], fps=10)
    np.testing.assert_array_equal(camera_index(images[:, 4:20].astype(np.uint8)), index["cameras/front"])
    expected = resize_with_pad(torch.zeros(3, 32, 48) + 0.5, 24)[0]  # where the policy puts content
    assert torch.equal(torch.from_numpy(images[0, :, :, 2] > 60), expected > 0.25)


def test_image_size_flag_takes_one_number():
    with pytest.raises(SystemExit):
        C.parse_args(["--raw", "r", "--out", "o", "--image-size", "480x640"])
    assert C.parse_args(["--raw", "r", "--out", "o", "--image-size", "224"]).image_size == 224


# ----------------------------------------------------------------------------- dropped frames report
def test_dropped_frames_are_reported_per_stream(tmp_path):
    root = tmp_path / "raw"
    drop = {"cameras/front": range(10, 14), "tactile/left": range(30, 36)}
    clocks = make_episode(root, "ep_0", seed=5, drop=drop, nominal_hz={"tactile/right": 80.0})
    report = run(root, tmp_path / "out", max_gap_fraction=0.5)
    streams = report.episodes[0].streams
    _, _, gaps = brute_force_alignment(clocks["events"], fps=10)
    host = clocks["host"]
    for stream, dropped in (("cameras/front", 4), ("tactile/left", 6), ("robot/joint_state", 0)):
        s = streams[stream]
        assert (s.frames_in, s.dropped, s.expected) == (len(host[stream]), dropped, len(host[stream]) + dropped)
        assert s.gap_steps == gaps[stream] and not s.nominal_hz_declared
    assert gaps["tactile/left"] > 0 and gaps["cameras/front"] > 0
    right = streams["tactile/right"]  # declared at 80 Hz, recorded at 40 Hz: half the frames are missing
    assert right.nominal_hz_declared and right.nominal_hz == 80.0
    assert right.expected == round((host["tactile/right"][-1] - host["tactile/right"][0]) * 80) + 1
    assert right.dropped == right.expected - len(host["tactile/right"])
    prov = json.loads((tmp_path / "out" / C.PROVENANCE).read_text())
    assert prov["episodes"][0]["streams"]["tactile/left"]["dropped"] == 6
    table = C.summary_table(report)
    assert table.row_count == 1


# ----------------------------------------------------------------------------- --overwrite follows the writer's rule
def test_overwrite_replaces_only_a_tau_dataset(tmp_path):
    root = tmp_path / "raw"
    make_episode(root, "ep_0", seed=1)
    unrelated = tmp_path / "unrelated"
    unrelated.mkdir()
    (unrelated / "thesis.tex").write_text("years of work")
    with pytest.raises(DatasetExistsError, match="thesis.tex"):
        run(root, unrelated, overwrite=True)
    assert (unrelated / "thesis.tex").read_text() == "years of work"
    out = tmp_path / "out"
    run(root, out)
    run(root, out, overwrite=True)  # a τ data set: replaced
    (out / "notes.txt").write_text("mine")
    with pytest.raises(DatasetExistsError, match="notes.txt"):
        run(root, out, overwrite=True)
    assert (out / "notes.txt").read_text() == "mine"
    (out / "notes.txt").unlink()
    for record in ("tau_dataset.json", "tau_provenance.json"):  # the program's records of the set
        (out / "meta" / record).unlink()
    with pytest.raises(DatasetExistsError, match="not a data set this program wrote"):
        run(root, out, overwrite=True)
    empty = tmp_path / "empty"
    empty.mkdir()
    run(root, empty, overwrite=True)
    assert LeRobotDataset(empty).num_episodes == 1


def test_writer_reads_spooled_frames_back_in_chunks_without_changing_the_data(tmp_path, monkeypatch):
    """The writer buffers frames on disk and flushes them in chunks: one frame per chunk (many row
    groups) gives the same frames, the same frames handed to the video encoder, and the same stats
    as one chunk per episode. The encoded videos themselves are compared in tests/data/test_video.py
    (in a long test session libx264's output for the same input has differed, README: Videos)."""
    import pyarrow.parquet as pq

    from datamodules import video
    from datamodules.format import WriterConfig
    from datamodules.testing import write_tiny_dataset

    encoded: dict[str, list[bytes]] = {}
    append = video.VideoFileWriter.append

    def spy(self, frames):  # (T, H, W, 3) uint8: what the encoder is given
        encoded.setdefault(str(self.path.relative_to(self.path.parents[2])), []).append(frames.tobytes())
        return append(self, frames)

    monkeypatch.setattr(video.VideoFileWriter, "append", spy)
    whole = write_tiny_dataset(tmp_path / "whole")
    given_whole, encoded = encoded, {}
    chunked = write_tiny_dataset(tmp_path / "chunked", config=WriterConfig(flush_mb=1e-6))
    assert given_whole.keys() == encoded.keys() and len(given_whole) == 3
    for file, frames in given_whole.items():
        assert b"".join(frames) == b"".join(encoded[file]), file
    assert pq.ParquetFile(chunked / "data/chunk-000/file-000.parquet").num_row_groups == 12 + 9 + 15 + 10
    a, b = LeRobotDataset(whole), LeRobotDataset(chunked)
    for ep in range(a.num_episodes):
        fa, fb = a.episode_frames(ep), b.episode_frames(ep)
        for key in fa:
            if key.startswith("observation.images."):  # lossy h264 of the same frames
                np.testing.assert_allclose(fa[key], fb[key], atol=16, err_msg=key)
            else:
                np.testing.assert_array_equal(fa[key], fb[key], err_msg=key)
    assert_stats_equal_but_images_close(
        *(json.loads((root / "meta/stats.json").read_text()) for root in (whole, chunked))
    )
    episodes = "meta/episodes/chunk-000/file-000.parquet"
    assert pq.read_table(whole / episodes).equals(pq.read_table(chunked / episodes))  # stats of the given frames


def test_writer_keeps_no_part_of_a_refused_frame(tmp_path):
    """A frame refused for its last key leaves nothing in the other keys' buffers (they would
    shift every later frame of the episode by one)."""
    from datamodules.format import DatasetWriter, tau_features

    writer = DatasetWriter.create(tmp_path / "ds", fps=10, features=tau_features({}, tactile_shape=(3, 2, 2)))

    def frame(i: int, action_dim: int = 8) -> dict:
        return {
            "observation.tactile.left": np.full((3, 2, 2), i, np.float16),
            "observation.tactile.right": np.full((3, 2, 2), -i, np.float16),
            "observation.state": np.full(8, i, np.float32),
            "action": np.full(action_dim, i, np.float32),
            "stage": 0,
        }

    writer.add_frame(frame(0), task=TASK)
    with pytest.raises(SchemaError, match="action"):
        writer.add_frame(frame(9, action_dim=7), task=TASK)
    writer.add_frame(frame(1), task=TASK)
    writer.save_episode()
    frames = LeRobotDataset(writer.finalize()).episode_frames(0)
    assert frames["observation.tactile.left"][:, 0, 0, 0].tolist() == [0, 1]
    assert frames["observation.state"][:, 0].tolist() == [0, 1]


# ----------------------------------------------------------------------------- joint tolerance floor
def test_joint_streams_have_a_tolerance_floor(tmp_path):
    """A 70 ms hole in a 100 Hz joint stream is no gap under the 50 ms floor... only without it."""
    root = tmp_path / "raw"
    clocks = make_episode(root, "ep_0", seed=11, drop={"robot/joint_state": range(100, 106)})
    floored = run(root, tmp_path / "a").episodes[0].gaps
    _, _, expected = brute_force_alignment(clocks["events"], fps=10)
    assert floored == expected and floored["robot/joint_state"] == 0
    bare = run(root, tmp_path / "b", joint_min_tolerance_s=1e-3, max_gap_fraction=1.0).episodes[0].gaps
    _, _, expected = brute_force_alignment(clocks["events"], fps=10, joint_min_tolerance_s=1e-3)
    assert bare == expected and bare["robot/joint_state"] > 0
    long_hole = make_episode(root, "ep_1", seed=12, drop={"robot/joint_state": range(60, 90)})  # 300 ms
    shutil.rmtree(root / "ep_0")
    gaps = run(root, tmp_path / "c", max_gap_fraction=1.0).episodes[0].gaps
    assert gaps == brute_force_alignment(long_hole["events"], fps=10)[2] and gaps["robot/joint_state"] >= 2


# ----------------------------------------------------------------------------- recording.json (tau.teleop)
def test_recorder_counts_from_recording_json_are_reported(tmp_path, capsys):
    root = tmp_path / "raw"
    clocks = make_episode(root, "ep_0", seed=3)
    n_front = len(clocks["host"]["cameras/front"])
    record = {"streams": {"cameras/front": {"frames": n_front, "drops": 4, "rejected": 1, "nominal_hz": 30}}}
    (root / "ep_0" / "recording.json").write_text(json.dumps(record))
    assert C.main(["--raw", str(root), "--out", str(tmp_path / "out"), "--task", TASK, "--no-progress"]) == 0
    assert "frames dropped (4 dropped and 1 rejected by the recorders)" in capsys.readouterr().out
    prov = json.loads((tmp_path / "out" / C.PROVENANCE).read_text())
    front = prov["episodes"][0]["streams"]["cameras/front"]
    assert front["recorder"] == {"frames": n_front, "drops": 4, "rejected": 1, "nominal_hz": 30.0}
    assert front["nominal_hz"] == 30.0 and front["nominal_hz_declared"]  # meta.json declares none: the recorder's
    record["streams"]["cameras/front"]["frames"] = n_front + 2  # the files no longer match what was recorded
    (root / "ep_0" / "recording.json").write_text(json.dumps(record))
    with pytest.raises(SchemaError, match="recording.json's frame count") as info:
        run(root, tmp_path / "again")
    assert info.value.key == "streams.cameras/front.frames" and info.value.file.endswith("recording.json")
