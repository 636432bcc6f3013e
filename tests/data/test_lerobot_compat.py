"""LeRobot compatibility, checked with LeRobot 0.4.4's own code in a venv of its own (slow tier).

LeRobot pins torch<2.11, so it cannot share τ's environment: the session fixture makes a venv with
`pip install lerobot==0.4.4` (torch 2.10, about 8 GB, about 4 minutes) under
`$XDG_CACHE_HOME/tau/lerobot-0.4.4` (or `$TAU_LEROBOT_VENV`), reused by every later run on the
machine (and by both tests of a CI run). Its default video decoder, torchcodec, needs FFmpeg's
shared libraries, so both directions use `video_backend="pyav"`. The tests skip, saying why, only
when that install itself fails (no index reachable, no disk).

1. LeRobot's `LeRobotDataset` loads a τ data set, tactile maps included, value for value.
2. τ trains on a data set written by LeRobot's `create` / `add_frame` / `save_episode` / `finalize`.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from datamodules.format import LeRobotDataset
from datamodules.testing import tiny_action, tiny_state, tiny_tactile, write_tiny_dataset

pytestmark = pytest.mark.slow
LEROBOT = "lerobot==0.4.4"
SCRIPTS = Path(__file__).parent / "lerobot"


def _venv_dir() -> Path:
    if os.environ.get("TAU_LEROBOT_VENV"):
        return Path(os.environ["TAU_LEROBOT_VENV"])
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return cache / "tau" / "lerobot-0.4.4"


@pytest.fixture(scope="session")
def lerobot_python() -> Path:
    venv = _venv_dir()
    python, done = venv / "bin" / "python", venv / ".tau-installed"
    if done.is_file() and done.read_text().strip() == LEROBOT and python.is_file():
        return python
    steps = [
        [sys.executable, "-m", "venv", "--clear", str(venv)],
        [str(python), "-m", "pip", "install", "--disable-pip-version-check", "-q", LEROBOT],
    ]
    for cmd in steps:
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
        if run.returncode != 0:
            pytest.skip(f"cannot install {LEROBOT} into {venv} ({' '.join(cmd[-2:])}): {run.stderr[-1500:]}")
    done.write_text(LEROBOT + "\n")
    return python


def _run(python: Path, script: str, *args: str, tmp: Path) -> str:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "HF_LEROBOT_HOME": str(tmp / "hf_lerobot"), "PYTHONPATH": ""}
    run = subprocess.run(
        [str(python), str(SCRIPTS / script), *args], capture_output=True, text=True, timeout=1200, env=env
    )
    assert run.returncode == 0, run.stderr[-4000:]
    return run.stdout


def test_lerobot_loads_a_tau_dataset_with_its_tactile_maps(lerobot_python, tmp_path):
    root = write_tiny_dataset(tmp_path / "tau")
    ours = LeRobotDataset(root)
    indices = [0, 13, 30, 45]  # first frame, inside later episodes, the last frame
    out = json.loads(_run(lerobot_python, "load_tau_dataset.py", str(root), *map(str, indices), tmp=tmp_path))
    assert out["version"] == "0.4.4" and (out["num_episodes"], out["num_frames"]) == (4, 46)
    for item in out["items"]:
        ep, t = item["episode_index"], item["frame_index"]
        assert ours.episodes[ep].from_index + t == item["index"]
        for side, key in ((0, "tactile_left"), (1, "tactile_right")):
            np.testing.assert_array_equal(np.asarray(item[key], np.float32), tiny_tactile(ep, t, side, (3, 8, 10)))
        np.testing.assert_array_equal(np.asarray(item["state"], np.float32), tiny_state(ep, t))
        np.testing.assert_array_equal(np.asarray(item["action"], np.float32), tiny_action(ep, t))
        assert item["task"] == ours.episodes[ep].task
        front = ours.video_frames(ep, "observation.images.front", [t])[0].transpose(2, 0, 1) / 255.0
        assert np.abs(np.asarray(item["front"]) - front).max() < 1e-6  # the same decoded frame


def _expected_frame():
    spec = importlib.util.spec_from_file_location("write_lerobot_dataset", SCRIPTS / "write_lerobot_dataset.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_tau_trains_on_a_dataset_lerobot_wrote(lerobot_python, tmp_path, capsys):
    from tau.train import train
    from tests.framework.conftest import compose_train

    root = tmp_path / "from_lerobot"
    _run(lerobot_python, "write_lerobot_dataset.py", str(root), tmp=tmp_path)
    writer = _expected_frame()
    ds = LeRobotDataset(root)
    assert ds.num_episodes == len(writer.LENGTHS) and ds.tau_stats is None  # LeRobot writes no τ extras
    for ep, n in enumerate(writer.LENGTHS):
        data = ds.episode_frames(ep, ["observation.tactile.left", "observation.state"])
        want = [writer.expected_frame(ep, t) for t in range(n)]
        np.testing.assert_array_equal(data["observation.tactile.left"], [w["observation.tactile.left"] for w in want])
        np.testing.assert_array_equal(data["observation.state"], [w["observation.state"] for w in want])
    before = sorted(p.name for p in (root / "meta").iterdir())
    cfg = compose_train(
        ["trainer.max_steps=3", "data.val_fraction=0", "test_after_fit=false", "trainer.val_check_interval=3"],
        tmp_path / "run",
        root,
    )
    metrics, objects = train(cfg)
    assert np.isfinite(metrics["train/loss"]) and objects["trainer"].global_step == 3
    assert "tau_stats.json missing" in capsys.readouterr().err  # said so, and computed for the run:
    assert (tmp_path / "run" / "data_stats" / "tau_stats.json").is_file()
    assert sorted(p.name for p in (root / "meta").iterdir()) == before  # LeRobot's data set is untouched
