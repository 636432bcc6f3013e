"""Nothing lost: no writer or generator deletes or overwrites a directory this program did not create."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from datamodules import synthetic as S
from datamodules.errors import DataError, DatasetExistsError
from datamodules.format import DatasetWriter, LeRobotDataset, why_not_replaceable
from datamodules.testing import one_episode_writer, write_tiny_dataset


def _folder_of_unrelated_files(path):
    path.mkdir()
    (path / "thesis.tex").write_text("years of work")
    (path / "figures").mkdir()
    (path / "figures" / "plot.png").write_bytes(b"\x89PNG")
    return path


def _snapshot(path):
    return {p.relative_to(path): p.read_bytes() for p in sorted(path.rglob("*")) if p.is_file()}


def _lerobot_written_copy(tiny_root, dst):
    """A v3 data set this program did not write: the tiny set without τ's records."""
    shutil.copytree(tiny_root, dst)
    (dst / "meta" / "tau_dataset.json").unlink()
    return dst


# ----------------------------------------------------------------------------- the writer's rule
def test_writer_overwrite_refuses_what_it_did_not_write(tmp_path, tiny_root):
    unrelated = _folder_of_unrelated_files(tmp_path / "unrelated")
    foreign = _lerobot_written_copy(tiny_root, tmp_path / "foreign")
    for path, what in ((unrelated, "thesis.tex"), (foreign, "no meta/tau_dataset.json")):
        before = _snapshot(path)
        with pytest.raises(DatasetExistsError, match=what):
            one_episode_writer(path, overwrite=True)
        assert _snapshot(path) == before
    assert not list(tmp_path.glob(".*tmp-*"))  # refused before any temp dir was made


def test_writer_overwrite_replaces_its_own_data_set_and_an_empty_directory(tmp_path, tiny_root):
    own = tmp_path / "own"
    shutil.copytree(tiny_root, own)
    one_episode_writer(own, overwrite=True).finalize()
    assert LeRobotDataset(own).num_frames == 3
    empty = tmp_path / "empty"
    empty.mkdir()
    one_episode_writer(empty).finalize()  # an empty directory loses nothing, even without overwrite
    assert LeRobotDataset(empty).num_frames == 3
    assert json.loads((empty / "meta" / "tau_dataset.json").read_text())["written_by"].endswith("DatasetWriter")


def test_writer_refuses_files_added_to_its_data_set(tmp_path, tiny_root):
    own = tmp_path / "own"
    shutil.copytree(tiny_root, own)
    (own / "notes.txt").write_text("mine")
    with pytest.raises(DatasetExistsError, match="notes.txt"):
        one_episode_writer(own, overwrite=True)
    (own / "notes.txt").unlink()
    (own / "meta" / "annotations.csv").write_text("mine")
    assert "annotations.csv" in why_not_replaceable(own)


def test_swap_checks_the_root_again(tmp_path, tiny_root):
    """Files that appear in the root while a write runs are not deleted by the swap."""
    own = tmp_path / "own"
    shutil.copytree(tiny_root, own)
    writer = one_episode_writer(own, overwrite=True)
    (own / "appeared.txt").write_text("written meanwhile")
    with pytest.raises(DatasetExistsError, match="appeared.txt"):
        writer.finalize()
    assert (own / "appeared.txt").read_text() == "written meanwhile"
    writer.abort()
    assert not writer.tmp.exists()


# ----------------------------------------------------------------------------- the generators
def test_sim_ensure_dataset_refuses_a_root_it_did_not_collect(tmp_path, tiny_root):
    """`python train.py data.root=DIR` (data=sim) deleted DIR and filled it with simulated data."""
    from tau.sim.collect import ensure_dataset

    unrelated = _folder_of_unrelated_files(tmp_path / "unrelated")
    real = tmp_path / "real"
    shutil.copytree(tiny_root, real)  # a data set, but not one the simulator collected
    for path, what in ((unrelated, "thesis.tex"), (real, "not one the simulator collected")):
        before = _snapshot(path)
        with pytest.raises(DatasetExistsError, match=f"not a data set TacAura-Sim collected.*{what}"):
            ensure_dataset(path, tasks="plug_insertion", episodes_per_task=1)
        assert _snapshot(path) == before


def test_train_with_data_root_refuses_before_collecting(tmp_path):
    from tau.train import train
    from tests.framework.conftest import compose_train

    unrelated = _folder_of_unrelated_files(tmp_path / "unrelated")
    before = _snapshot(unrelated)
    cfg = compose_train([f"data.root={unrelated}", "trainer.max_steps=1"], tmp_path / "run")
    with pytest.raises(DatasetExistsError, match="thesis.tex"):
        train(cfg)
    assert _snapshot(unrelated) == before


def test_sim_record_is_written_inside_the_atomic_write(tmp_path, monkeypatch):
    """A set on disk always has its record: the generator recognises its own sets after a crash too."""
    from tau.sim import collect as C

    seen = {}
    real_finalize = DatasetWriter.finalize

    def finalize(self, extra_meta=None):
        seen.update(extra_meta or {})
        return real_finalize(self, extra_meta)

    monkeypatch.setattr(DatasetWriter, "finalize", finalize)
    root = C.ensure_dataset(tmp_path / "sim", tasks="plug_insertion", episodes_per_task=1, image_size=32)
    assert C.SIM_RECORD in seen and (root / "meta" / C.SIM_RECORD).is_file()
    assert why_not_replaceable(root) is None
    stamp = (root / "meta" / "info.json").stat().st_mtime_ns
    assert C.ensure_dataset(root, tasks="plug_insertion", episodes_per_task=1, image_size=32) == root
    assert (root / "meta" / "info.json").stat().st_mtime_ns == stamp  # cached


def test_sim_record_without_newer_fields_still_matches(tmp_path):
    """Fields added to CollectConfig later compare at their defaults: no silent re-collection."""
    from tau.sim import collect as C

    cfg = C.CollectConfig(task="plug_insertion", episodes=1, out=str(tmp_path), image_size=32, overwrite=True)
    record = {"config": json.loads(json.dumps(C.asdict(cfg))), "sim_version": C.SIM_VERSION}
    del record["config"]["randomization"], record["config"]["camera_preset"]
    record["config"]["out"] = "/somewhere/else"
    assert C._same_collection(record, cfg)
    record["config"]["seed"] = 1
    assert not C._same_collection(record, cfg)


def test_synthetic_refuses_foreign_roots_and_keeps_its_record_in_the_atomic_write(tmp_path, tiny_root):
    real = tmp_path / "real"
    shutil.copytree(tiny_root, real)
    with pytest.raises(DatasetExistsError, match="not a synthetic data set"):
        S.ensure_dataset(real, episodes=1, image_size=32)
    root = S.ensure_dataset(tmp_path / "syn", episodes=1, image_size=32)
    assert S.read_params(root) == S.SyntheticConfig(episodes=1, image_size=32).params()
    assert why_not_replaceable(root) is None


def test_synthetic_raw_overwrite_replaces_only_its_own_recording(tmp_path):
    cfg, raw = S.SyntheticConfig(episodes=1, image_size=32), S.RawRecordingConfig()
    unrelated = _folder_of_unrelated_files(tmp_path / "unrelated")
    before = _snapshot(unrelated)
    with pytest.raises(DatasetExistsError, match="did not write"):
        S.write_raw_recording(unrelated, cfg, raw, overwrite=True)
    assert _snapshot(unrelated) == before
    out = S.write_raw_recording(tmp_path / "raw", cfg, raw)
    assert S.write_raw_recording(out, cfg, raw, overwrite=True) == out  # its own: replaced
    assert sorted(p.name for p in out.iterdir()) == ["episode_000000", "synthetic_raw.json"]
    assert S.main(["--out", str(unrelated), "--episodes", "1", "--overwrite"]) == 2
    assert _snapshot(unrelated) == before


def test_tiny_writer_marks_its_sets(tmp_path):
    root = write_tiny_dataset(tmp_path / "ds", lengths=(3,))
    assert (root / "meta" / "tau_dataset.json").is_file() and why_not_replaceable(root) is None


# ----------------------------------------------------------------------------- raw recordings
def _raw_streams(n: int = 4):
    """The smallest valid episode for write_raw_episode: (meta, cameras, tactile, joint_state, leader)."""
    from datamodules.raw import RawEpisodeMeta

    ts = 1000.0 + np.arange(n) / 10.0
    meta = RawEpisodeMeta(cameras=("front",), tactile=("left", "right"), task="t")
    cameras = {"front": (np.zeros((n, 16, 16, 3), np.uint8), ts)}
    tactile = {s: (np.zeros((n, 3, 4, 4), np.float16), ts) for s in ("left", "right")}
    joints = (np.zeros((n, 8), np.float32), ts)
    return meta, cameras, tactile, joints, joints


def _users_raw_episode(path):
    """An episode someone recorded with their own tools: it looks like a raw episode, without our marker."""
    path.mkdir(parents=True)
    (path / "meta.json").write_text('{"cameras": ["front"], "tactile": ["left", "right"]}\n')
    (path / "robot").mkdir()
    (path / "robot" / "joint_state.npy").write_bytes(b"the user's joints")
    (path / "notes.txt").write_text("take 3 was the good one")
    return path


def test_write_raw_episode_never_writes_into_an_episode_it_did_not_write(tmp_path):
    from datamodules.raw import write_raw_episode

    theirs = _users_raw_episode(tmp_path / "ep")
    before = _snapshot(theirs)
    with pytest.raises(DatasetExistsError, match=r"already exists and is not empty.*file='.*ep'"):
        write_raw_episode(theirs, *_raw_streams())
    assert _snapshot(theirs) == before
    with pytest.raises(DatasetExistsError, match=r"not a raw episode this program wrote \(no tau_raw_episode.json\)"):
        write_raw_episode(theirs, *_raw_streams(), overwrite=True)
    assert _snapshot(theirs) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep"]  # refused before any temp dir was made


def test_write_raw_episode_overwrite_replaces_only_its_own_episode(tmp_path):
    from datamodules.raw import RAW_EPISODE_MARKER, RawEpisode, why_episode_not_replaceable, write_raw_episode

    empty = tmp_path / "empty"
    empty.mkdir()
    write_raw_episode(empty, *_raw_streams())  # an empty directory loses nothing, even without overwrite
    assert len(RawEpisode(empty).joints("robot/joint_state")) == 4
    own = write_raw_episode(tmp_path / "own", *_raw_streams())
    assert json.loads((own / RAW_EPISODE_MARKER).read_text())["written_by"] == "datamodules.raw.write_raw_episode"
    with pytest.raises(DatasetExistsError, match="already exists"):
        write_raw_episode(own, *_raw_streams(5))  # its own, but no overwrite: refused
    write_raw_episode(own, *_raw_streams(5), overwrite=True)
    assert len(RawEpisode(own).joints("robot/joint_state")) == 5
    (own / "episode.json").write_text('{"task": "annotated later"}')  # a user's annotation
    (own / "tactile" / "left.png").write_bytes(b"\x89PNG")
    before = _snapshot(own)
    with pytest.raises(DatasetExistsError, match=r"did not make: \['episode.json'\]"):
        write_raw_episode(own, *_raw_streams(), overwrite=True)
    (own / "episode.json").unlink()
    assert "its tactile/ holds files write_raw_episode did not make: ['left.png']" in why_episode_not_replaceable(own)
    (own / "episode.json").write_text('{"task": "annotated later"}')
    assert _snapshot(own) == before
    assert not list(tmp_path.glob(".*"))  # no temp or moved-aside directory left


def test_write_raw_episode_is_all_or_nothing(tmp_path, monkeypatch):
    """A write that fails part way leaves no episode directory (its temp dir is removed)."""
    from datamodules import raw as R

    def fail(path, array):
        raise OSError("disk full")

    monkeypatch.setattr(R, "save_npy", fail)
    with pytest.raises(OSError, match="disk full"):
        R.write_raw_episode(tmp_path / "ep", *_raw_streams())
    assert list(tmp_path.iterdir()) == []


def test_task_table_is_merged_and_a_clash_or_bad_file_refused(tmp_path):
    from datamodules.errors import SchemaError
    from datamodules.raw import add_to_task_table, read_task_table

    (tmp_path / "tasks.json").write_text('{"mine": "my task"}')
    add_to_task_table(tmp_path, {"new": "t"})
    assert read_task_table(tmp_path) == {"mine": "my task", "new": "t"}
    with pytest.raises(DatasetExistsError, match=r"another task.*key='mine' \| value='my task' \| expected='x'"):
        add_to_task_table(tmp_path, {"mine": "x"})
    (tmp_path / "tasks.json").write_text('["not", "a table"]')
    with pytest.raises(SchemaError, match="tasks.json must map"):
        add_to_task_table(tmp_path, {"new": "t"})
    assert (tmp_path / "tasks.json").read_text() == '["not", "a table"]'
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tasks.json"]  # no temp file left


def test_sim_collect_raw_adds_to_raw_dir_and_loses_nothing(tmp_path):
    """`collect --raw` into a directory overwrote tasks.json and same-named episode folders."""
    from datamodules.raw import RawEpisode, list_episodes, read_task_table
    from tau.sim.collect import CollectConfig, collect

    marker = "tau_raw_episode.json"  # datamodules.raw.RAW_EPISODE_MARKER

    raw = tmp_path / "raw"
    _users_raw_episode(raw / "stamp_press_0000")  # the name the collector's first episode had
    (raw / "tasks.json").write_text(json.dumps({"stamp_press_0000": "my own task"}))
    (raw / "README.txt").write_text("recorded on the real robot")
    before = _snapshot(raw)
    cfg = dict(task="stamp_press", episodes=1, out=str(raw), image_size=32, raw=True)
    collect(CollectConfig(**cfg))
    assert {p: b for p, b in _snapshot(raw).items() if p.name != "tasks.json" and p.parts[0] != "stamp_press_0001"} == {
        p: b for p, b in before.items() if p.name != "tasks.json"
    }  # every file that was there is there, unchanged; only the new episode was added
    assert read_task_table(raw) == {
        "stamp_press_0000": "my own task",
        "stamp_press_0001": "press the stamp onto the paper",
    }
    first = _snapshot(raw / "stamp_press_0001")
    seed1 = json.loads((raw / "stamp_press_0001" / marker).read_text())["record"]["seed"]

    collect(CollectConfig(**cfg))  # the same command again: one more, new demonstration
    assert [p.name for p in list_episodes(raw)] == ["stamp_press_0000", "stamp_press_0001", "stamp_press_0002"]
    assert _snapshot(raw / "stamp_press_0001") == first
    assert _snapshot(raw / "stamp_press_0000") == {
        p.relative_to("stamp_press_0000"): b for p, b in before.items() if p.parts[0] == "stamp_press_0000"
    }
    seed2 = json.loads((raw / "stamp_press_0002" / marker).read_text())["record"]["seed"]
    assert seed2 != seed1  # a seed already in RAW_DIR is skipped, not recorded twice
    assert list(read_task_table(raw)) == ["stamp_press_0000", "stamp_press_0001", "stamp_press_0002"]
    assert len(RawEpisode(raw / "stamp_press_0002").header().joints) == 2
    assert not list(raw.glob(".*"))


def test_sim_collect_raw_refuses_overwrite_and_a_bad_task_table_before_collecting(tmp_path):
    from datamodules.errors import SchemaError
    from tau.sim.collect import CollectConfig, collect

    raw = tmp_path / "raw"
    raw.mkdir()
    (raw / "tasks.json").write_text("{not json")
    with pytest.raises(ValueError, match="overwrite does not apply with --raw"):
        collect(CollectConfig(task="stamp_press", episodes=1, out=str(raw), raw=True, overwrite=True))
    with pytest.raises((SchemaError, DataError), match=r"cannot read JSON.*tasks.json"):
        collect(CollectConfig(task="stamp_press", episodes=1, out=str(raw), raw=True))
    assert sorted(p.name for p in raw.iterdir()) == ["tasks.json"] and (raw / "tasks.json").read_text() == "{not json"
