"""DataLoader workers after a main-process read: `python benchmarks/worker_fork.py [--runs 20]`.

Each run is a fresh interpreter (timeout 60 s) on a tiny data set, in one of three orders:
- `dm_then_dm`: iterate one DataModule with 0 workers, then another with 2 (the old test's order);
- `same_dataset`: read samples of a data set in this process, then load the same data set (the only
  holder of its reader) with 2 workers;
- `same_dataset_gc`: as `same_dataset`, with a full garbage collection in each worker at start (what a
  long training eventually does), the deterministic form of the deadlock fixed in datamodules/video.py.
Prints the passes per order and the fork hook's cost, and writes benchmarks/results/worker_fork.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results" / "worker_fork.json"
REPO = Path(__file__).resolve().parents[1]

_RUN = """
import gc, sys
import torch
from torch.utils.data import DataLoader
from datamodules.datamodule import TacAuraDataModule, _worker_init
from datamodules.format import LeRobotDataset

root, order = sys.argv[1], sys.argv[2]
kw = dict(image_size=32, tactile_size=10, action_horizon=4, future_offsets=[1, 3], batch_size=4, val_fraction=0.0)


def init_then_collect(worker_id):
    _worker_init(worker_id)
    gc.collect()


def batches(dm, n=3):
    it = iter(dm.train_dataloader())
    return [next(it) for _ in range(n)]


if order == "dm_then_dm":
    dm0 = TacAuraDataModule(root, **kw)
    dm0.setup()
    a = batches(dm0)
    dm2 = TacAuraDataModule(root, num_workers=2, **kw)
    dm2.setup()
    b = batches(dm2)
    assert [x["episode_index"].tolist() for x in a] == [x["episode_index"].tolist() for x in b]
else:
    dm = TacAuraDataModule(root, **kw)
    dm.setup()
    ds = dm.train_dataset
    ds.reader = LeRobotDataset(root)
    want = [ds[i] for i in range(8)]
    init = init_then_collect if order == "same_dataset_gc" else _worker_init
    got = list(DataLoader(ds, batch_size=4, sampler=range(8), num_workers=2, worker_init_fn=init))
    torch.testing.assert_close(got[1]["images"]["side"][3], want[7]["images"]["side"])
print("OK")
"""


def run_order(root: Path, order: str, runs: int) -> dict:
    passed, seconds = 0, []
    env = dict(os.environ, PYTHONPATH=str(REPO))
    for _ in range(runs):
        start = time.perf_counter()
        try:
            out = subprocess.run(
                [sys.executable, "-c", _RUN, str(root), order], env=env, capture_output=True, text=True, timeout=60
            )
            passed += out.returncode == 0 and "OK" in out.stdout
        except subprocess.TimeoutExpired:
            pass  # the workers of a killed run die with it (PR_SET_PDEATHSIG in _worker_init)
        seconds.append(time.perf_counter() - start)
    return {"passed": passed, "runs": runs, "mean_s": sum(seconds) / len(seconds)}


def hook_cost_s(root: Path) -> dict:
    """The fork hook in a process holding the model code: with and without a pending collection."""
    code = (
        "import time, numpy as np; from tau.model import TauModel, TauConfig; TauModel(TauConfig());"
        "from datamodules import video; from datamodules.format import LeRobotDataset;"
        "import sys; r = LeRobotDataset(sys.argv[1]); r.video_frames(0, r.video_keys[0], np.arange(4));"
        "t = time.perf_counter(); video.close_open_readers(); a = time.perf_counter() - t;"
        "t = time.perf_counter(); video.close_open_readers(); b = time.perf_counter() - t; print(a, b)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(root)], env=dict(os.environ, PYTHONPATH=str(REPO)), capture_output=True
    )
    first, again = (float(x) for x in out.stdout.split())
    return {"after_a_read_s": first, "nothing_opened_since_s": again}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=20)
    args = parser.parse_args()
    sys.path.insert(0, str(REPO))
    from datamodules.testing import write_tiny_dataset

    with tempfile.TemporaryDirectory() as tmp:
        root = write_tiny_dataset(Path(tmp) / "ds")
        results = {o: run_order(root, o, args.runs) for o in ("dm_then_dm", "same_dataset", "same_dataset_gc")}
        results["fork_hook"] = hook_cost_s(root)
    for order, r in results.items():
        print(f"{order:<16} {r}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
