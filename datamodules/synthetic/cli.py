"""The command line: `python -m datamodules.synthetic --out DIR --episodes N [--seed S] [--image-size 64]
[--overwrite] [--raw]`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from datamodules.errors import DatasetExistsError
from datamodules.synthetic.dataset import write_dataset
from datamodules.synthetic.episodes import SyntheticConfig
from datamodules.synthetic.raw import RawRecordingConfig, write_raw_recording


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m datamodules.synthetic", description="SynthSim: a numpy-only TacAura-like data set"
    )
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--image-size", type=int, default=64, help="square camera image side")
    parser.add_argument(
        "--overwrite", action="store_true", help="replace an existing output this generator wrote (nothing else)"
    )
    parser.add_argument(
        "--raw", action="store_true", help="write a raw multi-rate recording (datamodules.raw) instead of a data set"
    )
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    import time

    args = parse_args(argv)
    config = SyntheticConfig(episodes=args.episodes, seed=args.seed, image_size=args.image_size)
    if args.out.exists() and any(args.out.iterdir()) and not args.overwrite:
        print(f"error: {args.out} exists and is not empty (pass --overwrite to replace it)", file=sys.stderr)
        return 2
    start = time.perf_counter()
    try:
        if args.raw:
            write_raw_recording(args.out, config, RawRecordingConfig(), overwrite=args.overwrite, progress=True)
        else:
            write_dataset(args.out, config, overwrite=args.overwrite, progress=True)
    except DatasetExistsError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {config.episodes} episodes to {args.out} in {time.perf_counter() - start:.1f} s")
    return 0
