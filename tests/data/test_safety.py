"""Nothing lost: no writer or generator deletes or overwrites a directory this program did not create."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from datamodules import synthetic as S
from datamodules.errors import DatasetExistsError
from datamodules.format import DatasetWriter, LeRobotDataset, tau_features, why_not_replaceable
from datamodules.testing import write_tiny_dataset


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


def _one_episode_writer(root, **kw):
    w = DatasetWriter.create(root, fps=10, features=tau_features({"front": (16, 16)}, tactile_shape=(3, 4, 4)), **kw)
    for _ in range(3):
        w.add_frame(
            {
                "observation.images.front": np.zeros((16, 16, 3), np.uint8),
                "observation.tactile.left": np.zeros((3, 4, 4), np.float16),
                "observation.tactile.right": np.zeros((3, 4, 4), np.float16),
                "observation.state": np.zeros(8, np.float32),
                "action": np.zeros(8, np.float32),
                "stage": 0,
            },
            task="t",
        )
    w.save_episode()
    return w


# ----------------------------------------------------------------------------- the writer's rule
def test_writer_overwrite_refuses_what_it_did_not_write(tmp_path, tiny_root):
    unrelated = _folder_of_unrelated_files(tmp_path / "unrelated")
    foreign = _lerobot_written_copy(tiny_root, tmp_path / "foreign")
    for path, what in ((unrelated, "thesis.tex"), (foreign, "no meta/tau_dataset.json")):
        before = _snapshot(path)
        with pytest.raises(DatasetExistsError, match=what):
            _one_episode_writer(path, overwrite=True)
        assert _snapshot(path) == before
    assert not list(tmp_path.glob(".*tmp-*"))  # refused before any temp dir was made


def test_writer_overwrite_replaces_its_own_data_set_and_an_empty_directory(tmp_path, tiny_root):
    own = tmp_path / "own"
    shutil.copytree(tiny_root, own)
    _one_episode_writer(own, overwrite=True).finalize()
    assert LeRobotDataset(own).num_frames == 3
    empty = tmp_path / "empty"
    empty.mkdir()
    _one_episode_writer(empty).finalize()  # an empty directory loses nothing, even without overwrite
    assert LeRobotDataset(empty).num_frames == 3
    assert json.loads((empty / "meta" / "tau_dataset.json").read_text())["written_by"].endswith("DatasetWriter")


def test_writer_refuses_files_added_to_its_data_set(tmp_path, tiny_root):
    own = tmp_path / "own"
    shutil.copytree(tiny_root, own)
    (own / "notes.txt").write_text("mine")
    with pytest.raises(DatasetExistsError, match="notes.txt"):
        _one_episode_writer(own, overwrite=True)
    (own / "notes.txt").unlink()
    (own / "meta" / "annotations.csv").write_text("mine")
    assert "annotations.csv" in why_not_replaceable(own)


def test_swap_checks_the_root_again(tmp_path, tiny_root):
    """Files that appear in the root while a write runs are not deleted by the swap."""
    own = tmp_path / "own"
    shutil.copytree(tiny_root, own)
    writer = _one_episode_writer(own, overwrite=True)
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
