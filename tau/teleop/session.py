"""A teleoperation session: the control loop, one recorder per stream, episodes written atomically.

Episode controls (the live page's buttons and keys, the terminal keys, or the Python API):

- ``start``: a new take of the next episode (``episode_<k>``, k one more than the largest in
  RAW_DIR, looked up again at every start); in the simulator the scene is reset to a new seed first.
- ``stop``: the take is checked (every stream has samples, the files read back with
  ``datamodules.raw``) and committed by renaming its temporary directory onto ``RAW_DIR/episode_<k>``;
  the episode counter advances.
- ``discard``: the take is deleted; the counter stays, so the next take records the same episode.
- ``rerecord``: discard and start again at once.
- ``estop``: the emergency stop (the robot holds its position); a take in progress is discarded,
  because a stopped demonstration is not a demonstration of the task (``estop_take=keep`` saves it,
  marked in recording.json). ``reset_estop`` releases it.

Nothing that exists in RAW_DIR is modified: episodes are only ever added (a commit never renames
onto an existing entry, not even an empty directory), a lock file keeps a second session out,
``discard`` deletes only the take's own temporary directory, and a take that fails its read-back
check is kept hidden (``.episode_<k>.take<n>.<pid>.invalid``) and reported instead of being
committed or deleted.
Each episode gets ``meta.json`` (datamodules.raw) and ``recording.json`` (what the recorders
measured: frames, drops, rejected samples, rates per stream; control rate and clamps; the seed).
"""

from __future__ import annotations

import datetime
import fcntl
import json
import os
import re
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from datamodules.errors import DataError
from datamodules.format.io import rename_no_replace
from datamodules.raw import RawEpisode, RawEpisodeMeta
from tau.teleop.clock import now
from tau.teleop.control import ControlLoop
from tau.teleop.devices.base import Follower, JointStateSampler
from tau.teleop.leaders.base import Leader
from tau.teleop.recorder import StreamRecorder, TakeStreamStats
from tau.teleop.safety import Deadman, SafetyConfig, SafetyFilter
from tau.teleop.streams import DropInjector, PolledSource, QueueSource, Source
from tau.teleop.writers import Take, warm_up_video_encoder

EPISODE_RE = re.compile(r"^episode_(\d{4,})$")
STREAM_RE = re.compile(r"^(cameras/[\w-]+|tactile/[\w-]+|robot/joint_state|robot/leader_joints)$")
LOCK_NAME = ".tau_record.lock"
RECORDING_FORMAT = 1


class SessionError(RuntimeError):
    pass


@dataclass
class SessionConfig:
    """Args:
    out: RAW_DIR (created if absent; episodes are added, nothing existing is touched).
    task: the task text written into every episode's meta.json.
    control_hz: leader -> follower rate; joint_hz: the robot/joint_state recorder's rate.
    safety: clamps, mismatch check and the deadman mode.
    min_take_s: a take shorter than this is refused at stop (too short to align at 10 Hz).
    max_take_s: a take is stopped (and committed) after this long (0 = no limit).
    latency_s: per-stream device latency written to meta.json (datamodules.sync).
    tactile_dtype: float16 (half the bytes; the sim's kPa maps fit) | float32.
    estop_take: what the emergency stop does to a take in progress: discard (default: a stopped
        demonstration is not one of the task) | keep (saved, ``recording.json`` says it was stopped).
    """

    out: Path
    task: str
    control_hz: float = 100.0
    joint_hz: float = 100.0
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    min_take_s: float = 0.5
    max_take_s: float = 0.0
    latency_s: dict[str, float] = field(default_factory=dict)
    tactile_dtype: str = "float16"
    estop_take: str = "discard"

    def __post_init__(self) -> None:
        self.out = Path(self.out)
        if not self.task or not self.task.strip():
            raise ValueError('SessionConfig.task: give the task text (task="insert the plug")')
        if self.control_hz < 100:
            raise ValueError(f"SessionConfig.control_hz={self.control_hz}; teleoperation needs >= 100 Hz")
        if self.estop_take not in ("discard", "keep"):
            raise ValueError(f"SessionConfig.estop_take={self.estop_take!r}; expected discard or keep")
        if self.tactile_dtype not in ("float16", "float32"):
            raise ValueError(f"SessionConfig.tactile_dtype={self.tactile_dtype!r}; expected float16 or float32")


class Session:
    def __init__(
        self,
        cfg: SessionConfig,
        follower: Follower,
        leader: Leader,
        sensors: list[Source] = (),
        reset_scene=None,
        drop_frames: dict | None = None,
    ):
        """``drop_frames`` = {stream: predicate(frame)}: fault injection (tests, benchmarks)."""
        self.cfg, self.follower, self.leader = cfg, follower, leader
        self.reset_scene = reset_scene  # callable(seed) run in the control thread before each take
        self.lock = threading.RLock()
        self.commands = QueueSource("robot/leader_joints", "joints", cfg.control_hz)
        joint_state = PolledSource("robot/joint_state", "joints", cfg.joint_hz, JointStateSampler(follower))
        sources = [*follower.sources(), *sensors, joint_state, self.commands]
        drop_frames = dict(drop_frames or {})
        sources = [DropInjector(s, drop_frames.pop(s.name)) if s.name in drop_frames else s for s in sources]
        if drop_frames:
            raise SessionError(f"drop_frames names unknown streams {sorted(drop_frames)}")
        names = [s.name for s in sources]
        if len(set(names)) != len(names):
            raise SessionError(f"two sources share a stream name: {names}")
        bad = [n for n in names if not STREAM_RE.match(n)]
        if bad:
            raise SessionError(f"stream names {bad} are not raw-format streams (cameras/<name>, tactile/<name>)")
        self.recorders = {s.name: StreamRecorder(s, cfg.tactile_dtype) for s in sources}
        self.cameras = tuple(n.split("/", 1)[1] for n in names if n.startswith("cameras/"))
        self.tactile = tuple(n.split("/", 1)[1] for n in names if n.startswith("tactile/"))
        RawEpisodeMeta(self.cameras, self.tactile, follower.robot_type, dict(cfg.latency_s), cfg.task)  # validates
        self.safety = SafetyFilter(cfg.safety, cfg.control_hz)
        self.deadman = Deadman(cfg.safety.deadman, cfg.safety.deadman_timeout_s)
        self.control = ControlLoop(
            follower, leader, self.safety, self.deadman, cfg.control_hz, self.commands, cfg.safety.max_mismatch_rad
        )
        self.out = self.open_out(cfg.out)  # last: a session that fails its checks creates nothing
        self.next_index = self.first_free_index()
        self.take: Take | None = None
        self.take_t0 = 0.0
        self.take_seed: int | None = None
        self.take_control0: dict = {}
        self.attempts = 0
        self.committed: list[str] = []
        self.discarded = 0
        self.message = f"ready: the next episode is episode_{self.next_index:04d}"
        self.last_episode: dict | None = None
        self.started = False
        self.monitor_stop = threading.Event()
        self.monitor = threading.Thread(target=self.watch, name="session-monitor", daemon=True)

    # ---- output directory ----------------------------------------------------------------------
    def open_out(self, out: Path) -> Path:
        if out.exists() and not out.is_dir():
            raise SessionError(f"out={out} exists and is not a directory")
        out.mkdir(parents=True, exist_ok=True)
        self.lock_file = open(out / LOCK_NAME, "a+")  # noqa: SIM115 -- held for the whole session
        try:
            fcntl.flock(self.lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.lock_file.close()
            raise SessionError(f"another recording session is writing into {out} ({LOCK_NAME} is locked)") from None
        leftovers = sorted(p.name for p in out.iterdir() if p.name.startswith(".episode_"))
        if leftovers:
            print(f"note: {out} holds takes of an interrupted or failed session (left as they are): {leftovers}")
        return out

    def first_free_index(self) -> int:
        taken = [int(m.group(1)) for p in self.out.iterdir() if (m := EPISODE_RE.match(p.name))]
        return max(taken, default=-1) + 1

    # ---- lifecycle -----------------------------------------------------------------------------
    def start(self, warmup_s: float = 20.0) -> Session:
        """Start every thread and wait until each stream has delivered a frame (devices up, the
        renderers' shaders compiled), so the first take does not start inside a warm-up stall."""
        for rec in self.recorders.values():
            rec.start()
        self.leader.start()
        self.control.start()
        self.monitor.start()
        self.started = True
        deadline = now() + warmup_s
        while now() < deadline and any(r.latest is None and r.error is None for r in self.recorders.values()):
            time.sleep(0.02)
        cameras = [r.latest.value.shape for r in self.recorders.values() if r.kind == "camera" and r.latest is not None]
        if cameras:
            warm_up_video_encoder(*cameras[0][:2])
        silent = {n: r.error or "no frame yet" for n, r in self.recorders.items() if r.latest is None}
        if silent:
            self.message = f"warning: streams without frames after {warmup_s:.0f} s: {silent}"
            print(self.message)
        return self

    def close(self) -> None:
        with self.lock:
            if self.take is not None:
                self.discard_take("session closed during a take")
        self.monitor_stop.set()
        if self.started:
            self.control.stop()
            for rec in self.recorders.values():
                rec.stop()
        self.leader.close()
        self.follower.close()
        fcntl.flock(self.lock_file, fcntl.LOCK_UN)
        self.lock_file.close()
        (self.out / LOCK_NAME).unlink(missing_ok=True)

    def __enter__(self) -> Session:
        return self.start() if not self.started else self

    def __exit__(self, *exc) -> None:
        self.close()

    def watch(self) -> None:
        """Stops a take at max_take_s; surfaces recorder and control errors (1 s checks)."""
        while not self.monitor_stop.wait(0.2):
            with self.lock:
                if self.take is not None and self.cfg.max_take_s > 0 and now() - self.take_t0 > self.cfg.max_take_s:
                    self.stop_episode(reason=f"take reached max_take_s={self.cfg.max_take_s}")

    # ---- episode controls ----------------------------------------------------------------------
    def start_episode(self) -> dict:
        with self.lock:
            if self.take is not None:
                return self.reply(False, "already recording: stop or discard first")
            if self.control.error is not None:
                return self.reply(False, f"the control loop stopped: {self.control.error}")
            if self.control.estopped:
                return self.reply(False, "emergency stop latched: release it first")
            seed = None
            if self.reset_scene is not None:
                seed = self.attempts
                self.control.call(lambda: self.reset_scene(seed))
            # the first free index again: an episode directory put into RAW_DIR since is never written over
            self.next_index = max(self.next_index, self.first_free_index())
            name = f"episode_{self.next_index:04d}"
            try:
                self.take = Take(self.out, name, f"{self.attempts}.{os.getpid()}")
            except FileExistsError as err:
                return self.reply(False, f"cannot start a take: {err}")
            self.attempts += 1
            self.take_t0, self.take_seed = now(), seed
            self.take_control0 = self.control_counters()
            for rec in self.recorders.values():
                rec.begin(self.take.dir, self.take_t0)
            return self.reply(True, f"recording {name} (take {self.attempts})")

    def stop_episode(self, reason: str = "") -> dict:
        with self.lock:
            if self.take is None:
                return self.reply(False, "not recording")
            take, t_stop, counters = self.take, now(), self.control_counters()
            for rec in self.recorders.values():
                rec.stop_at(t_stop)
            stats = {name: rec.end() for name, rec in self.recorders.items()}
            self.take = None
            problem = self.take_problem(stats, t_stop)
            if problem is not None:
                take.discard()
                self.discarded += 1
                return self.reply(False, f"take of {take.name} not kept: {problem}")
            self.write_meta(take, stats, t_stop, counters, reason)
            try:
                check_episode(take.dir, self.recorders)
            except (DataError, OSError, ValueError) as err:
                kept = take.dir.with_name(take.dir.name.replace(".tmp", ".invalid"))
                try:
                    rename_no_replace(take.dir, kept)
                except OSError:
                    kept = take.dir  # a same-named directory of an earlier session: left alone, the take stays
                return self.reply(False, f"take of {take.name} failed its read-back check ({err}); kept at {kept}")
            try:
                path = take.commit()
            except FileExistsError as err:  # an entry of that name appeared during the take: nothing replaced
                return self.reply(False, f"take of {take.name} not committed: {err}")
            self.committed.append(take.name)
            self.next_index += 1
            self.last_episode = {"name": take.name, "duration_s": round(t_stop - self.take_t0, 2), "reason": reason}
            suffix = f" ({reason})" if reason else ""
            return self.reply(True, f"saved {path.name}{suffix}; the next episode is episode_{self.next_index:04d}")

    def discard_episode(self, reason: str = "discarded") -> dict:
        with self.lock:
            if self.take is None:
                return self.reply(False, "not recording")
            name = self.take.name
            self.discard_take(reason)
            return self.reply(True, f"{reason}: the take of {name} was deleted; the next take records {name} again")

    def discard_take(self, reason: str) -> None:
        for rec in self.recorders.values():
            rec.end()
        self.take.discard()
        self.take = None
        self.discarded += 1

    def rerecord(self) -> dict:
        with self.lock:
            if self.take is not None:
                self.discard_episode("re-record")
            return self.start_episode()

    def estop(self, reason: str = "emergency stop pressed") -> dict:
        self.control.estop(reason)
        with self.lock:
            if self.take is not None and self.cfg.estop_take == "keep":
                saved = self.stop_episode(reason="emergency stop")
                return self.reply(True, f"EMERGENCY STOP: the robot holds its position; {saved['message']}")
            if self.take is not None:
                self.discard_take("emergency stop")
                return self.reply(True, "EMERGENCY STOP: the robot holds its position; the take was discarded")
        return self.reply(True, "EMERGENCY STOP: the robot holds its position")

    def reset_estop(self) -> dict:
        self.control.reset_estop()
        return self.reply(True, "emergency stop released")

    def enable(self, pressed: bool) -> None:
        """Deadman heartbeat (hold mode) or switch (toggle mode)."""
        if self.deadman.mode == "toggle":
            self.deadman.toggle(pressed)
        else:
            self.deadman.hold(pressed)

    def reply(self, ok: bool, message: str) -> dict:
        self.message = message
        return {"ok": ok, "message": message}

    # ---- checks and metadata -------------------------------------------------------------------
    def take_problem(self, stats: dict[str, TakeStreamStats], t_stop: float) -> str | None:
        if t_stop - self.take_t0 < self.cfg.min_take_s:
            return f"shorter than min_take_s={self.cfg.min_take_s} s"
        empty = [name for name, s in stats.items() if s.frames < 2]
        if empty:
            return f"streams {empty} recorded fewer than 2 samples (check the devices: {self.device_errors()})"
        return None

    def device_errors(self) -> dict:
        return {n: r.error for n, r in self.recorders.items() if r.error} or "no recorder error"

    def control_counters(self) -> dict:
        c = self.control
        return {"ticks": c.ticks, "skipped": c.skipped, "engaged": c.engaged_ticks, **self.safety.counts.to_json()}

    def write_meta(
        self, take: Take, stats: dict[str, TakeStreamStats], t_stop: float, counters: dict, reason: str
    ) -> None:
        meta = RawEpisodeMeta(
            self.cameras, self.tactile, self.follower.robot_type, dict(self.cfg.latency_s), self.cfg.task
        )
        write_json(take.dir / "meta.json", meta.to_json())
        c0, c1 = self.take_control0, counters  # control counters at the take's start and stop
        duration = t_stop - self.take_t0
        control = {k: c1[k] - c0[k] for k in c1}
        control.update(nominal_hz=self.cfg.control_hz, rate_hz=round(control["ticks"] / duration, 2) if duration else 0)
        record = {
            "recording_format": RECORDING_FORMAT,
            "episode": take.name,
            "take": take.attempt,
            "task": self.cfg.task,
            "host_t_start": self.take_t0,
            "host_t_stop": t_stop,
            "duration_s": duration,
            "started_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            "scene_seed": self.take_seed,
            "ended_by": reason or "stop",
            "leader": type(self.leader).__name__,
            "follower": type(self.follower).__name__,
            "control": control,
            "streams": {
                name: {**s.to_json(), "nominal_hz": self.recorders[name].source.nominal_hz} for name, s in stats.items()
            },
        }
        write_json(take.dir / "recording.json", record)

    # ---- live view -----------------------------------------------------------------------------
    def status(self) -> dict:
        with self.lock:
            recording = self.take is not None
            return {
                "state": "recording" if recording else "idle",
                "episode": self.take.name if recording else f"episode_{self.next_index:04d}",
                "take_s": round(now() - self.take_t0, 2) if recording else 0.0,
                "episodes_saved": len(self.committed),
                "takes_discarded": self.discarded,
                "message": self.message,
                "last_episode": self.last_episode,
                "task": self.cfg.task,
                "out": str(self.out),
                "deadman": self.deadman.mode,
                "control": self.control.status(),
                "leader": {"type": type(self.leader).__name__, **self.leader.status()},
                "follower": {"type": type(self.follower).__name__, **self.follower.status()},
                "streams": {name: rec.status() for name, rec in self.recorders.items()},
            }


def write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


def check_episode(path: Path, recorders: dict[str, StreamRecorder]) -> None:
    """Read the take back with the converter's reader: timestamps valid, counts equal (DataError)."""
    raw = RawEpisode(path)
    for stream in raw.meta.stream_names:
        kind = recorders[stream].kind
        if kind == "camera":
            frames = raw.camera_shape(stream.split("/", 1)[1])[0]
            n_ts = len(raw.timestamps(stream))
            if frames != n_ts:
                raise DataError(f"video holds {frames} frames for {n_ts} timestamps", file=path, key=stream)
        elif kind == "tactile":
            raw.tactile(stream.split("/", 1)[1])
        else:
            raw.joints(stream)
