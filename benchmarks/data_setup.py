"""DataModule setup cost: `python benchmarks/data_setup.py [--episodes 40 --length 90 --tactile 3 24 32]`.

Setup loads and validates the statistics, checks the numeric columns of every episode the run reads
(NaN/inf, timestamps) and computes c̄ on the training maps at the model's tactile resolution
(datamodules/cbar.py). This times `setup()` on a generated data set (the default: the size of the
embedded sim set, 40 episodes x 90 frames, 3x24x32 maps) at Rt = 64 (tiny) and 224 (π0.5), best of
`--repeat`, prints it and writes benchmarks/results/data_setup.json.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results" / "data_setup.json"


def time_setup(root: Path, size: int, repeat: int) -> float:
    from datamodules.datamodule import TacAuraDataModule

    best = float("inf")
    for _ in range(repeat):
        dm = TacAuraDataModule(
            str(root),
            cameras=["front"],
            target_cameras=["front"],
            image_size=size,
            tactile_size=size,
            action_horizon=10,
        )
        start = time.perf_counter()
        dm.setup()
        best = min(best, time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--length", type=int, default=90)
    parser.add_argument("--tactile", type=int, nargs=3, default=(3, 24, 32))
    parser.add_argument("--sizes", type=int, nargs="+", default=(64, 224))
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    from datamodules.testing import write_tiny_dataset

    with tempfile.TemporaryDirectory() as tmp:
        root = write_tiny_dataset(
            Path(tmp) / "ds",
            lengths=[args.length] * args.episodes,
            cameras=("front",),
            tactile_shape=tuple(args.tactile),
        )
        frames = args.episodes * args.length
        res = {
            "cpu_count": os.cpu_count(),
            "episodes": args.episodes,
            "frames": frames,
            "tactile_shape": list(args.tactile),
            "setup_s": {str(size): time_setup(root, size, args.repeat) for size in args.sizes},
        }
    res["setup_ms_per_1000_frames"] = {k: 1000 * v / frames * 1000 for k, v in res["setup_s"].items()}
    print(json.dumps(res, indent=2))
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
