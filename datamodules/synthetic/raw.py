"""SynthSim as a raw multi-rate recorder (datamodules.raw format): cameras, tactile and joints at their
own device rates, with start offsets, jitter, drops and latencies, for the converter's tests."""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datamodules.synthetic.episodes import TASKS, SyntheticConfig, plan_episode
from datamodules.synthetic.operator import Trajectory, joint_vector
from datamodules.synthetic.render import CAMERAS
from datamodules.synthetic.world import World
from tau.sensors import SENSORS

RAW_MARKER = "synthetic_raw.json"  # RAW_DIR/synthetic_raw.json: this generator wrote the recording


@dataclass(frozen=True)
class RawRecordingConfig:
    """Device rates and clock imperfections of an emitted raw recording (see datamodules.raw).

    Args:
        camera_fps / tactile_fps / joint_hz: nominal device rates.
        max_start_delay_s: each stream starts up to this late and stops up to this early.
        jitter_s: uniform timestamp jitter half-width, as a fraction of each stream's period.
        drop_fraction: fraction of camera and tactile frames dropped at random.
        latency_s: per-stream device latency written to meta.json (host stamp = event + latency).
        host_clock_s: host-monotonic clock value at the episode's first event (not zero, as in life).
    """

    camera_fps: int = 15
    tactile_fps: int = 40
    joint_hz: int = 100
    max_start_delay_s: float = 0.3
    jitter_s: float = 0.1
    drop_fraction: float = 0.0
    latency_s: dict[str, float] = field(default_factory=lambda: {f"cameras/{c}": 0.03 for c in CAMERAS})
    host_clock_s: float = 1000.0

    def __post_init__(self) -> None:
        for name in ("camera_fps", "tactile_fps", "joint_hz"):
            if getattr(self, name) < 1:
                raise ValueError(f"RawRecordingConfig.{name}={getattr(self, name)}; expected >= 1")
        if not 0.0 <= self.jitter_s < 0.5:
            raise ValueError(f"RawRecordingConfig.jitter_s={self.jitter_s}; expected in [0, 0.5) periods")
        if not 0.0 <= self.drop_fraction < 1.0:
            raise ValueError(f"RawRecordingConfig.drop_fraction={self.drop_fraction}; expected in [0, 1)")


def world_at(traj: Trajectory, t: float) -> World:
    """World at continuous time t (s): continuous quantities interpolated between 10 Hz steps."""
    k = min(int(np.floor(t * 10.0)), len(traj.worlds) - 2)
    a, b, w = traj.worlds[k], traj.worlds[k + 1], t * 10.0 - k
    out = a.copy()
    out.ee = (1 - w) * a.ee + w * b.ee
    out.opening = (1 - w) * a.opening + w * b.opening
    out.force = (1 - w) * a.force + w * b.force
    out.grip_force = (1 - w) * a.grip_force + w * b.grip_force
    return out


def event_times(
    rng: np.random.Generator, duration: float, rate: int, cfg: RawRecordingConfig, droppable: bool
) -> np.ndarray:
    start, stop = rng.uniform(0, cfg.max_start_delay_s, 2)
    n = int(np.floor((duration - start - stop) * rate)) + 1
    ts = start + np.arange(n) / rate + rng.uniform(-cfg.jitter_s, cfg.jitter_s, n) / rate
    if droppable and cfg.drop_fraction > 0:
        ts = ts[rng.uniform(size=n) >= cfg.drop_fraction]
    return np.clip(ts, 0.0, duration)  # (N,) strictly increasing: jitter < half a period


def write_raw_episode_from_plan(path: Path, config: SyntheticConfig, raw: RawRecordingConfig, index: int) -> None:
    from datamodules.raw import RawEpisodeMeta, write_raw_episode

    scene, traj, renderer, touch = plan_episode(config, index)
    rng = np.random.default_rng([config.seed, index, 1])
    duration = (len(traj.worlds) - 1) / 10.0
    host = {}

    def stamp(stream: str, ts: np.ndarray) -> np.ndarray:
        host[stream] = raw.host_clock_s + ts + raw.latency_s.get(stream, 0.0)
        return host[stream]

    cam_ts = {c: event_times(rng, duration, raw.camera_fps, raw, True) for c in CAMERAS}
    cameras = {
        c: (np.stack([renderer.render(world_at(traj, t))[c] for t in ts]), stamp(f"cameras/{c}", ts))
        for c, ts in cam_ts.items()
    }
    tac_ts = {s: event_times(rng, duration, raw.tactile_fps, raw, True) for s in SENSORS}
    tactile = {
        s: (np.stack([touch.sense(world_at(traj, t))[s] for t in ts]), stamp(f"tactile/{s}", ts))
        for s, ts in tac_ts.items()
    }
    js, lj = (event_times(rng, duration, raw.joint_hz, raw, False) for _ in range(2))
    worlds = [world_at(traj, t) for t in js]
    state = joint_vector(np.stack([w.ee for w in worlds]), np.array([w.opening for w in worlds]))
    knots = np.arange(len(traj.cmds)) / 10.0
    cmd = np.stack([np.interp(lj, knots, traj.cmds[:, d]) for d in range(3)], axis=1)
    action = joint_vector(cmd, np.interp(lj, knots, traj.grip_cmds))
    meta = RawEpisodeMeta(cameras=CAMERAS, tactile=SENSORS, latency_s=dict(raw.latency_s), task=TASKS[scene.task])
    write_raw_episode(
        path,
        meta,
        cameras,
        tactile,
        (state, stamp("robot/joint_state", js)),
        (action, stamp("robot/leader_joints", lj)),
        camera_fps=raw.camera_fps,
    )


def write_raw_recording(
    out: str | Path, config: SyntheticConfig, raw: RawRecordingConfig, overwrite: bool = False, progress: bool = False
) -> Path:
    """A raw recording directory (one ``episode_XXXXXX`` per episode) for the converter, written into a
    temporary directory and renamed onto out. An existing out is replaced only with overwrite=True and
    only if it is empty or a recording this generator wrote (its marker, episode directories only)."""
    from tqdm import tqdm

    out = Path(out)
    _check_raw_out(out, overwrite)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        for index in tqdm(range(config.episodes), desc="raw episodes", disable=not progress):
            write_raw_episode_from_plan(tmp / f"episode_{index:06d}", config, raw, index)
        (tmp / RAW_MARKER).write_text(json.dumps({"params": config.params()}, indent=2) + "\n")
        aside = None
        if out.exists():
            aside = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
            os.replace(out, aside / out.name)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if aside is not None:
        shutil.rmtree(aside, ignore_errors=True)
    return out


def _check_raw_out(out: Path, overwrite: bool) -> None:
    from datamodules.errors import DatasetExistsError

    if not out.exists() or (out.is_dir() and not any(out.iterdir())):
        return
    if not overwrite:
        raise DatasetExistsError("output directory exists and is not empty (pass overwrite=True)", file=out)
    entries = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    foreign = [n for n in entries if n != RAW_MARKER and not (n.startswith("episode_") and (out / n).is_dir())]
    if not (out / RAW_MARKER).is_file() or foreign:
        raise DatasetExistsError(
            f"refusing to replace a directory this generator did not write (no {RAW_MARKER}, or other entries: "
            f"{(foreign or entries)[:8]})",
            file=out,
        )
