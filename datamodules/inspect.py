"""`python -m datamodules.inspect DIR [--check [--skip-bad]]`: what is in a LeRobot v3 data set.

Prints episodes, frames, fps, features, tasks and a stats summary, after a cheap integrity check of
every file (each data parquet's footer and row count, each video's container header): a truncated
or missing file fails here, exit 1. `--check` also reads and decodes every episode with full
validation (timestamps, NaN/inf, shapes, video pts) — the way to check converted data; it stops at
the first bad episode unless `--skip-bad`, which lists every bad episode (and why) instead.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

import numpy as np

from datamodules.errors import DataError
from datamodules.format import LeRobotDataset


def _fmt(values, digits: int = 3) -> str:
    arr = np.asarray(values, dtype=np.float64).reshape(-1)
    return "[" + ", ".join(f"{v:.{digits}g}" for v in arr) + "]"


def summary_lines(ds: LeRobotDataset) -> list[str]:
    lengths = np.asarray([e.length for e in ds.episodes])
    lines = [
        f"data set   {ds.root}",
        f"format     LeRobot {ds.info.get('codebase_version')}  robot_type={ds.info.get('robot_type')}",
        f"episodes   {ds.num_episodes}",
        f"frames     {ds.num_frames}  (length min/mean/max {lengths.min()}/{lengths.mean():.1f}/{lengths.max()})",
        f"fps        {ds.fps}  ({ds.num_frames / ds.fps:.1f} s in total)",
        "features",
    ]
    for key, feat in ds.features.items():
        codec = feat.get("info", {}).get("video.codec") if feat["dtype"] == "video" else None
        lines.append(f"  {key:<32} {feat['dtype']:<8} {tuple(feat['shape'])}" + (f"  codec={codec}" if codec else ""))
    counts = {}
    for ep in ds.episodes:
        for task in ep.tasks:
            counts[task] = counts.get(task, 0) + 1
    lines.append(f"tasks      {len(ds.tasks)}")
    lines += [f"  [{i}] {task!r}  ({counts.get(task, 0)} episodes)" for i, task in enumerate(ds.tasks)]
    return lines + _stats_lines(ds)


def _stats_lines(ds: LeRobotDataset) -> list[str]:
    lines = ["stats"]
    if ds.stats is None:
        return lines + ["  meta/stats.json missing (python -m datamodules.stats DIR computes it)"]
    for key in ("observation.state", "action"):
        if key in ds.stats:
            lines.append(f"  {key} q01 {_fmt(ds.stats[key]['q01'])}")
            lines.append(f"  {key} q99 {_fmt(ds.stats[key]['q99'])}")
    tau = ds.tau_stats
    if tau is None:
        return lines + ["  meta/tau_stats.json missing"]
    if tau.get("tactile_scale") is not None:
        lines.append(
            f"  tactile scale per channel (normal, shear_x, shear_y) {_fmt(tau['tactile_scale'])}"
            f"  contact pixels {tau.get('contact_pixels')}"
        )
    if tau.get("tactile_scale_shared_shear") is not None:
        lines.append(f"  tactile scale, shared shear (normal, shear, shear) {_fmt(tau['tactile_scale_shared_shear'])}")
    lines.append("  c̄ (Eq. 8): computed by each run on its training split at the model's tactile resolution")
    return lines


def check_episodes(ds: LeRobotDataset, skip_bad: bool) -> list[tuple[int, str]]:
    """Read + decode every episode; returns [(episode, error)] (raises at the first unless skip_bad)."""
    bad = []
    for ep in range(ds.num_episodes):
        try:
            ds.episode_frames(ep)
        except DataError as err:
            if not skip_bad:
                raise
            bad.append((ep, str(err)))
    return bad


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m datamodules.inspect", description=__doc__.splitlines()[0])
    parser.add_argument("root")
    parser.add_argument("--check", action="store_true", help="read and validate every episode")
    parser.add_argument("--skip-bad", action="store_true", help="with --check: list bad episodes instead of stopping")
    args = parser.parse_args(argv)
    try:
        ds = LeRobotDataset(args.root)
        files = ds.check_files()
        print("\n".join(summary_lines(ds)))
        print(f"files      {files['data_files']} data file footers and {files['video_files']} video headers OK")
        if args.check:
            bad = check_episodes(ds, args.skip_bad)
            print(f"check      {ds.num_episodes - len(bad)}/{ds.num_episodes} episodes OK")
            for ep, why in bad:
                print(f"  skipped episode {ep}: {why}")
    except DataError as err:
        print(f"error: {err}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
