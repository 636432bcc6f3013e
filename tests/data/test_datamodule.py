"""The τ sample: keys/shapes, normalization, padding masks at episode ends, split, determinism."""

from __future__ import annotations

import gc
import itertools
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from datamodules.datamodule import TacAuraDataConfig, TacAuraDataModule, _worker_init, split_episodes
from datamodules.errors import DataError
from datamodules.format import LeRobotDataset
from datamodules.testing import tiny_action, tiny_image, tiny_state, tiny_tactile

LENGTHS = (12, 9, 15, 10)
SAMPLE_KEYS = {
    "images",
    "image_masks",
    "tactile",
    "state",
    "task",
    "actions",
    "action_is_pad",
    "future_images",
    "current_target_images",
    "future_tactile",
    "future_is_pad",
    "episode_index",
    "frame_index",
}


def _dm(root, **kw):
    args = dict(image_size=32, tactile_size=10, action_horizon=4, future_offsets=[1, 3], batch_size=4, val_fraction=0.0)
    args.update(kw)
    dm = TacAuraDataModule(str(root), **args)
    dm.setup()
    return dm


def test_batch_keys_and_shapes_follow_the_interface(tiny_root):
    dm = _dm(
        tiny_root,
        cameras=["front", "side", "wrist"],
        target_cameras=["front", "wrist"],
        image_size=24,
        tactile_size=16,
        action_horizon=5,
        future_offsets=[3, 6, 9],
        val_fraction=0.25,
    )
    batch = next(iter(dm.train_dataloader()))
    assert set(batch) == SAMPLE_KEYS
    B, R, Rt, H, K = 4, 24, 16, 5, 3
    for cam in ("front", "side", "wrist"):
        assert batch["images"][cam].shape == (B, 3, R, R) and batch["images"][cam].dtype == torch.float32
        assert batch["image_masks"][cam].dtype == torch.bool and batch["image_masks"][cam].shape == (B,)
    assert set(batch["future_images"]) == set(batch["current_target_images"]) == {"front", "wrist"}
    assert batch["future_images"]["wrist"].shape == (B, K, 3, R, R)
    assert batch["current_target_images"]["front"].shape == (B, 3, R, R)
    assert batch["tactile"].shape == (B, 2, 3, Rt, Rt) and batch["future_tactile"].shape == (B, K, 2, 3, Rt, Rt)
    assert batch["state"].shape == (B, 8) and batch["actions"].shape == (B, H, 8)
    assert batch["action_is_pad"].shape == (B, H) and batch["future_is_pad"].shape == (B, K)
    assert batch["episode_index"].dtype == torch.int64 and batch["frame_index"].shape == (B,)
    assert isinstance(batch["task"], list) and all(isinstance(t, str) for t in batch["task"])
    assert batch["images"]["front"].min() >= -1 and batch["images"]["front"].max() <= 1
    val = next(iter(dm.val_dataloader()))
    assert set(val) == SAMPLE_KEYS


def test_values_normalization_and_end_of_episode_padding(tiny_root):
    dm = _dm(tiny_root)
    ds, norm, scale = (
        dm.train_dataset,
        dm.normalizer,
        np.asarray(dm.processor.tactile_scale, np.float32)[:, None, None],
    )
    ep, t = 1, 7  # episode 1 has 9 frames: t+1 = 8 valid, t+3 = 10 past the end
    sample = ds[int(ds._starts[ds.episodes.index(ep)]) + t]
    assert (int(sample["episode_index"]), int(sample["frame_index"])) == (ep, t)
    torch.testing.assert_close(sample["state"], torch.tensor(norm.normalize("observation.state", tiny_state(ep, t))))
    assert sample["action_is_pad"].tolist() == [False, False, True, True]
    want = np.stack([tiny_action(ep, min(t + h, 8)) for h in range(4)])  # last action repeated
    torch.testing.assert_close(sample["actions"], torch.tensor(norm.normalize("action", want)))
    assert sample["future_is_pad"].tolist() == [False, True]
    for k, d in enumerate([1, 3]):
        for side in (0, 1):
            raw = tiny_tactile(ep, min(t + d, 8), side, (3, 8, 10)).astype(np.float32) / scale
            # (3, 8, 10) pad-resized to 10x10: rows 1..8, zero rows above and below (zero = no contact)
            torch.testing.assert_close(sample["future_tactile"][k, side, :, 1:9], torch.tensor(raw))
            assert float(sample["future_tactile"][k, side, :, 0].abs().max()) == 0.0
    last = sample["future_images"]["wrist"][1]  # t+3 past the end -> the episode's last frame
    want_img = torch.tensor(tiny_image(ep, 8, 2, (32, 32))).permute(2, 0, 1).float() / 255 * 2 - 1
    assert (last - want_img).abs().mean() < 0.03
    torch.testing.assert_close(sample["current_target_images"]["wrist"], sample["images"]["wrist"])


def test_first_and_last_frames_of_every_episode(tiny_root):
    ds = _dm(tiny_root, action_horizon=10, future_offsets=[9]).train_dataset
    for pos, ep in enumerate(ds.episodes):
        start, length = int(ds._starts[pos]), LENGTHS[ep]
        first, last = ds[start], ds[start + length - 1]
        assert first["action_is_pad"].sum() == max(0, 10 - length)
        assert last["action_is_pad"].tolist() == [False] + [True] * 9
        assert first["future_is_pad"].tolist() == [length <= 9] and last["future_is_pad"].tolist() == [True]


def test_episode_split_is_disjoint_and_seeded():
    train, val = split_episodes(50, 0.1, seed=3)
    assert not set(train) & set(val) and sorted(train + val) == list(range(50)) and len(val) == 5
    assert split_episodes(50, 0.1, seed=3) == (train, val) and split_episodes(50, 0.1, seed=4) != (train, val)
    assert len(split_episodes(2, 0.1, seed=0)[1]) == 1  # at least one val episode
    assert split_episodes(5, 0.0, seed=0)[1] == []


def test_no_val_frame_in_train(tiny_root):
    dm = _dm(tiny_root, val_fraction=0.25)
    one_epoch = math.ceil(len(dm.train_dataset) / dm.config.batch_size)  # the train stream is infinite
    train_eps = {int(e) for b in itertools.islice(dm.train_dataloader(), one_epoch) for e in b["episode_index"]}
    val_eps = {int(e) for b in dm.val_dataloader() for e in b["episode_index"]}
    assert train_eps == set(dm.train_episodes) and val_eps == set(dm.val_episodes) and not train_eps & val_eps


def test_augmentation_switch_touches_policy_views_only(tiny_root):
    plain = _dm(tiny_root).train_dataset[30]
    aug = _dm(tiny_root, augment=True).train_dataset[30]
    assert not torch.allclose(plain["images"]["front"], aug["images"]["front"])
    assert not torch.allclose(plain["images"]["wrist"], aug["images"]["wrist"])  # colour jitter
    torch.testing.assert_close(plain["current_target_images"]["wrist"], aug["current_target_images"]["wrist"])
    torch.testing.assert_close(plain["future_images"]["wrist"], aug["future_images"]["wrist"])


def _batches(dm, n=3):
    it = iter(dm.train_dataloader())
    return [next(it) for _ in range(n)]


def test_deterministic_under_seed(tiny_root):
    a, b = _batches(_dm(tiny_root, augment=True, seed=7)), _batches(_dm(tiny_root, augment=True, seed=7))
    c = _batches(_dm(tiny_root, augment=True, seed=8))
    for x, y in zip(a, b):
        assert x["episode_index"].tolist() == y["episode_index"].tolist()
        torch.testing.assert_close(x["images"]["front"], y["images"]["front"])
    assert a[0]["frame_index"].tolist() != c[0]["frame_index"].tolist()


@pytest.mark.timeout(120)
def test_two_workers_give_the_same_batches_as_zero(tiny_root):
    # In this process, after a 0-worker pass has opened decoders here (the order that deadlocked
    # forked workers before the parent closed its decoders at fork, datamodules/video.py).
    a = _batches(_dm(tiny_root, augment=True, seed=7))
    b = _batches(_dm(tiny_root, augment=True, seed=7, num_workers=2))
    for x, y in zip(a, b):
        assert x["episode_index"].tolist() == y["episode_index"].tolist()
        torch.testing.assert_close(x["images"]["front"], y["images"]["front"])
        torch.testing.assert_close(x["future_tactile"], y["future_tactile"])


@pytest.mark.timeout(120)
def test_workers_after_a_main_process_read_of_the_same_dataset(tiny_root):
    """The notebook / stats-pass / 0-worker-validation order: read here, then train with workers.

    The data set is the only holder of its reader, so a worker dropping the inherited reader leaves
    the parent's decoders to the worker's garbage collector (run here at once, as it eventually runs
    in a long training): with a decoder still open this deadlocked every time."""
    dm = _dm(tiny_root)
    ds = dm.train_dataset
    ds.reader = LeRobotDataset(tiny_root)  # held by the data set alone
    want = [ds[i] for i in range(8)]  # decoders open in this process
    loader = DataLoader(ds, batch_size=4, sampler=range(8), num_workers=2, worker_init_fn=_init_then_collect)
    got = list(loader)
    torch.testing.assert_close(got[1]["images"]["side"][3], want[7]["images"]["side"])
    torch.testing.assert_close(got[0]["tactile"][2], want[2]["tactile"])


def _init_then_collect(worker_id: int) -> None:
    _worker_init(worker_id)
    gc.collect()


LINUX_ONLY = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="os.fork and /proc: Linux")


@LINUX_ONLY
@pytest.mark.timeout(60)
def test_a_forked_child_never_inherits_an_open_decoder(tiny_root):
    reader = LeRobotDataset(tiny_root)
    reader.video_frames(0, "observation.images.front", np.arange(6))  # decoder with frame threads open
    pid = os.fork()
    if pid == 0:  # child: free the inherited reader, as a worker's garbage collector does
        try:
            reader.close()
            del reader
            gc.collect()
        finally:
            os._exit(0)
    exited = _reaped_within(pid, 20.0)
    if not exited:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    assert exited, "the child hung freeing a decoder opened by its parent"
    assert reader.video_frames(0, "observation.images.front", [2]).shape == (1, 32, 32, 3)  # reopened here


def _reaped_within(pid: int, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if os.waitpid(pid, os.WNOHANG) != (0, 0):
            return True
        time.sleep(0.05)
    return False


_ORPHAN_SCRIPT = """
import sys, time
from datamodules import datamodule as D
D.TacAuraDataset.__getitem__ = lambda self, item: time.sleep(3600)  # a worker stuck forever
dm = D.TacAuraDataModule(sys.argv[1], image_size=32, num_workers=2, val_fraction=0.0)
dm.setup()
next(iter(dm.train_dataloader()))
"""


@LINUX_ONLY
@pytest.mark.timeout(120)
def test_workers_die_with_their_parent(tiny_root, tmp_path):
    """A parent killed while its workers are stuck (a test timeout, kill -9) leaves no orphans."""
    proc = subprocess.Popen([sys.executable, "-c", _ORPHAN_SCRIPT, str(tiny_root)], cwd=str(Path(__file__).parents[2]))
    try:
        workers = []
        deadline = time.monotonic() + 90
        while len(workers) < 2 and time.monotonic() < deadline:
            workers = _children(proc.pid)
            time.sleep(0.2)
        assert len(workers) == 2, f"expected 2 workers, found {workers}"
        time.sleep(1.0)  # both workers past their init
    finally:
        proc.kill()
        proc.wait()
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and any(_alive(w) for w in workers):
        time.sleep(0.1)
    left = [w for w in workers if _alive(w)]
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert not left, f"orphan workers {left} outlived their parent"


def _children(pid: int) -> list[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return [int(c) for c in path.read_text().split()] if path.exists() else []


def _alive(pid: int) -> bool:
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    return "\nState:\tZ" not in status  # a zombie waits for its reaper only


@pytest.mark.parametrize(
    "bad, match",
    [
        (dict(future_offsets=[0, 3]), "future_offsets"),
        (dict(future_offsets=[3, 3]), "future_offsets"),
        (dict(cameras=[]), "cameras"),
        (dict(image_size=0), "image_size"),
        (dict(val_fraction=1.0), "val_fraction"),
        (dict(target_cameras=["wrist", "wrist"]), "target_cameras"),
        (dict(num_workers=-1), "num_workers"),
    ],
)
def test_config_is_validated(bad, match):
    with pytest.raises(ValueError, match=match):
        TacAuraDataConfig(root="x", **bad)


def test_tactile_size_defaults_to_image_size():
    assert TacAuraDataConfig(root="x", image_size=48).tactile_size == 48


def test_per_sample_decoding_matches_whole_episode_cache(tiny_root):
    whole = _dm(tiny_root, future_offsets=[1, 3, 9]).train_dataset
    seek = _dm(tiny_root, future_offsets=[1, 3, 9], cache_mb=0.01).train_dataset
    assert whole.decode_whole_episodes and not seek.decode_whole_episodes
    for index in (0, 11, 20, 45):
        a, b = whole[index], seek[index]
        torch.testing.assert_close(a["images"]["side"], b["images"]["side"])
        torch.testing.assert_close(a["future_images"]["wrist"], b["future_images"]["wrist"])
        torch.testing.assert_close(a["tactile"], b["tactile"])


# ----------------------------------------------------------------------------- split, tasks, config
def test_split_is_stratified_by_task():
    tasks = ["plug"] * 10 + ["usb"] * 10 + ["stamp"] * 3
    train, val = split_episodes(tasks, 0.1, seed=0)
    assert sorted(train + val) == list(range(23)) and not set(train) & set(val)
    held = [tasks[e] for e in val]
    assert sorted(held) == ["plug", "stamp", "usb"]  # one per task (round(0.3) = 0 -> at least 1)
    assert split_episodes(tasks, 0.1, seed=0) == (train, val) and split_episodes(tasks, 0.1, seed=1) != (train, val)
    assert split_episodes(tasks, 0.0, seed=0) == (list(range(23)), [])


def test_tasks_filter_trains_one_policy_per_task(tiny_root):
    dm = _dm(tiny_root, tasks=["press the stamp"])
    assert {dm.train_dataset.reader.episodes[e].task for e in dm.train_episodes} == {"press the stamp"}
    assert set(next(iter(dm.train_dataloader()))["task"]) == {"press the stamp"}
    with pytest.raises(DataError, match=r"data.tasks.*did you mean 'press the stamp'.*value='press the stmp'"):
        _dm(tiny_root, tasks=["press the stmp"])


def test_val_fraction_zero_trains_without_validation(tiny_root, tmp_path):
    from tau.train import train
    from tests.framework.conftest import compose_train

    cfg = compose_train(
        ["data.val_fraction=0", "trainer.max_steps=2", "trainer.val_check_interval=2"], tmp_path, tiny_root
    )
    metrics, objects = train(cfg)
    assert objects["datamodule"].val_episodes == [] and objects["datamodule"].val_dataloader() == []
    assert "train/loss" in metrics and not any(k.startswith("val/") for k in metrics)


def test_the_config_dataclass_is_the_one_source(tiny_root):
    from dataclasses import fields

    from omegaconf import OmegaConf

    from tests.framework.conftest import CONF_DIR

    with pytest.raises(ValueError, match="data.batchsize: unknown key .did you mean 'batch_size'"):
        TacAuraDataModule(str(tiny_root), batchsize=4)
    cfg = TacAuraDataConfig(root=str(tiny_root), image_size=32, tactile_size=10, action_horizon=4, future_offsets=[1])
    assert TacAuraDataModule(config=cfg).config is cfg
    known = {f.name for f in fields(TacAuraDataConfig)}
    for path in sorted((CONF_DIR / "data").glob("*.yaml")):
        keys = set(OmegaConf.load(path)) - {"_target_", "_convert_", "generator"}
        assert keys == known, (path.name, keys ^ known)
    OmegaConf.structured(TacAuraDataConfig)  # the field types are structured-config types
