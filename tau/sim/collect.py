"""Scripted-expert data collection: a τ (LeRobot v3) data set at 10 Hz, or raw multi-rate recordings.

    python -m tau.sim.collect task=plug_insertion episodes=100 out=DIR [seed=0 image_size=128 variant=nominal]
    python -m tau.sim.collect task=all episodes=20 out=DIR workers=2  # the four tasks in one data set
    python -m tau.sim.collect task=all variant=nominal,unseen_objects,distractors episodes=30 out=DIR  # + variants
    python -m tau.sim.collect task=usb_insertion episodes=5 out=RAW_DIR --raw

Frame t holds the observation at t, the action sent at t, and `stage` = the number of stages latched
before t (0 = none, 1 = Grasp/Pick reached, 2 = Align/Contact, 3 = done). Only successful expert
episodes are kept (the paper's 100 demonstrations per task are successful ones); a failed seed is
skipped and the next seed is tried, so episode i is not always seed + i (meta/tau_sim.json lists
the seeds).

`--raw` emits what real recorders would (datamodules/raw.py format): cameras at 15 FPS, tactile at
40 FPS, joint state and leader (commanded) joints at 100 Hz, each stream starting at its own random
offset, with timestamp jitter and a host-clock epoch, for the converter's end-to-end tests. Raw
episodes are added to RAW_DIR beside what it holds (`collect_raw`): nothing there is overwritten,
tasks.json is merged, and seeds already collected into RAW_DIR are skipped.
"""

from __future__ import annotations

import dataclasses
import json
import re
import sys
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from tau.sim.gl import use_headless_gl
from tau.sim.privileged import (  # re-exported: the collection's record layout
    PRIVILEGED_DIM,
    PRIVILEGED_KEY,
    PRIVILEGED_LAYOUT,
    PRIVILEGED_SLICES,
    WORKSPACE_ORIGIN,
)

if __name__ == "__main__":  # `python -m tau.sim.collect`: the GL backend before mujoco's first import
    use_headless_gl()

from tau.sim.env import EnvConfig, TacAuraEnv
from tau.sim.experts import ExpertConfig
from tau.sim.registry import (
    TASK_NAMES,
    VARIANTS,
    get_task,
    make_expert,
    parse_tasks,
    register_task,
    task_names,
)
from tau.sim.tactile import PADS, TactileConfig

# Bump when the simulator's scenes, physics or sensors change what a collection writes, so that
# cached data sets (`ensure_dataset`, the embedded default) are re-collected. 2: arm links collide.
# 3: every frame records the privileged object state (`observation.privileged`).
SIM_VERSION = 3


@dataclass(frozen=True)
class CollectConfig:
    """Args:
    task: a registered task name (tau/sim/registry.py), a comma list, or "all" (every registered task).
    episodes: successful episodes per task.
    out: output directory (data set root, or raw directory with --raw).
    seed: first episode seed; image_size: square camera resolution; tactile_height/width: taxel grid.
    variant: nominal | unseen_objects | distractors, or a comma list (each task collected in each variant,
        `episodes` each, in that order). Collection uses object / distractor set 0 of a variant
        (variant_index 0); set 1 is never collected, so eval's odd trials of a variant stay unseen.
    randomization: wide | moderate placement ranges; camera_preset: standard | close (EnvConfig).
        Both are stored in meta/tau_sim.json ("env"), so evaluation can render what training saw.
    tail_steps: frames kept after the final stage is reached.
    dart_std: DART execution noise (rad, `ExpertConfig.dart_std`; 0 = off, the default): the env executes
        the expert's joint targets plus a correlated perturbation, the set records the expert's targets.
        Episodes the perturbation makes fail are not kept, as every failed episode.
    raw: write raw multi-rate recordings instead of the 10 Hz data set.
    workers: rollout processes (the result does not depend on it).
    """

    task: str = "plug_insertion"
    episodes: int = 100
    out: str = ""
    seed: int = 0
    image_size: int = 128
    tactile_height: int = 24
    tactile_width: int = 32
    variant: str = "nominal"
    randomization: str = "wide"
    camera_preset: str = "standard"
    expert_noise: bool = True
    tail_steps: int = 3
    dart_std: float = 0.0
    raw: bool = False
    overwrite: bool = False
    workers: int = 1

    def __post_init__(self):
        if not self.out:
            raise ValueError("CollectConfig.out: give an output directory (out=DIR)")
        if self.episodes < 1:
            raise ValueError(f"CollectConfig.episodes={self.episodes}; expected >= 1")
        if self.dart_std < 0:
            raise ValueError(f"CollectConfig.dart_std={self.dart_std}; expected >= 0 (rad; 0 = no execution noise)")
        bad = [v for v in self.variants if v not in VARIANTS]
        if bad or not self.variants or len(set(self.variants)) != len(self.variants):
            raise ValueError(f"CollectConfig.variant={self.variant!r}; expected distinct values of {VARIANTS}")
        for t in self.tasks:  # CollectConfig.task: raises on an unknown task, with a did-you-mean
            for v in self.variants:
                self.env_config(t, variant=v)

    @property
    def tasks(self) -> tuple[str, ...]:
        return parse_tasks(self.task)

    @property
    def expert_config(self) -> ExpertConfig:
        return ExpertConfig(noise=self.expert_noise, dart_std=self.dart_std)  # validates dart_std

    @property
    def variants(self) -> tuple[str, ...]:
        return tuple(v for v in self.variant.split(",") if v)

    def env_config(self, task: str, **kw) -> EnvConfig:
        """The env every episode of `task` is collected in (validates the env options)."""
        tactile = TactileConfig(height=self.tactile_height, width=self.tactile_width)
        kw.setdefault("variant", self.variants[0])
        return EnvConfig(
            task=task,
            randomization=self.randomization,
            camera_preset=self.camera_preset,
            image_size=self.image_size,
            tactile=tactile,
            **kw,
        )


# The env options that decide what a policy sees; evaluation reads them back (`read_env_record`).
ENV_RECORD_KEYS = ("randomization", "camera_preset", "image_size", "cameras", "control_hz", "variant")


def env_record(env_cfg: EnvConfig) -> dict:
    """The parts of the collection env a policy trained on the set depends on (meta/tau_sim.json "env")."""
    rec = {k: getattr(env_cfg, k) for k in ENV_RECORD_KEYS}
    rec["cameras"] = list(rec["cameras"])
    rec["tactile"] = asdict(env_cfg.tactile)
    return rec


def read_env_record(root: str | Path) -> dict:
    """meta/tau_sim.json's "env" of a collected data set (sets older than the record: the defaults then)."""
    path = Path(root) / "meta" / "tau_sim.json"
    try:
        log = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: cannot read the simulator record ({e})") from e
    if "env" in log:
        return log["env"]
    default = env_record(EnvConfig(task=log["episodes"][0]["task"] if log.get("episodes") else TASK_NAMES[0]))
    return {**default, "image_size": log["config"]["image_size"], "variant": log["config"]["variant"]}


def privileged_vector(env: TacAuraEnv) -> np.ndarray | None:
    """The env's privileged object state as the (PRIVILEGED_DIM,) float32 vector of PRIVILEGED_LAYOUT.

    target = the hole entrance (insertion), the marked region's centre (erasing) or the paper's top
    (stamp). Tasks without a contact force or a coverage record 0 there. None for a task whose
    `privileged()` names no target frame (a registered task of the user's own): such a collection
    records no `observation.privileged` (`model=privileged` then refuses the data set)."""
    p = env.privileged()
    target = p.get("hole_pos", p.get("region_center", p.get("surface_pos")))
    target_mat = p.get("hole_mat", p.get("surface_mat"))
    if target is None or target_mat is None or "tcp_pos" not in p or "obj_pos" not in p:
        return None
    parts = [
        (p["tcp_pos"] - WORKSPACE_ORIGIN) * 10.0,
        (p["obj_pos"] - WORKSPACE_ORIGIN) * 10.0,
        p["obj_mat"][:, :2].T.reshape(6),
        (np.asarray(target) - WORKSPACE_ORIGIN) * 10.0,
        np.asarray(target_mat)[:, :2].T.reshape(6),
        (p["obj_pos"] - p["tcp_pos"]) * 100.0,
        [float(p.get("face_force", 0.0)) / 10.0],
        [float(p.get("coverage", 0.0))],
    ]
    vec = np.concatenate([np.asarray(x, dtype=np.float64).reshape(-1) for x in parts]).astype(np.float32)
    if vec.shape != (PRIVILEGED_DIM,) or not np.all(np.isfinite(vec)):
        raise ValueError(f"task {env.spec.name}: privileged vector {vec.shape} is not a finite ({PRIVILEGED_DIM},)")
    return vec


def displace_object(vec: np.ndarray, offset_m: np.ndarray) -> np.ndarray:
    """A privileged vector (PRIVILEGED_DIM,) whose object is read `offset_m` (3,) metres off: obj_pos_dm and
    obj_minus_tcp_cm move together, as a perception error of the object's position would move them."""
    out = np.array(vec, dtype=np.float32, copy=True)
    out[PRIVILEGED_SLICES["obj_pos_dm"]] += offset_m * 10.0
    out[PRIVILEGED_SLICES["obj_minus_tcp_cm"]] += offset_m * 100.0
    return out


def records_privileged(env_cfgs: list[EnvConfig]) -> bool:
    """Whether every task of a collection has the privileged object state (`privileged_vector`)."""
    for task in dict.fromkeys(c.task for c in env_cfgs):
        env = TacAuraEnv(next(dataclasses.replace(c, cameras=()) for c in env_cfgs if c.task == task))
        env.reset(0)
        if privileged_vector(env) is None:
            return False
    return True


def rollout(env: TacAuraEnv, seed: int, expert_cfg: ExpertConfig, tail_steps: int = 3) -> tuple[list[dict], dict]:
    """One expert episode; returns (frames [{obs, action, stage, privileged}], last info).

    `action` is the expert's label; with expert_cfg.dart_std > 0 the env executes the label plus the
    expert's DART perturbation of the joint targets (`Expert.executed`)."""
    obs = env.reset(seed)
    expert = make_expert(env, expert_cfg, seed)
    frames, stage, tail, info = [], 0, 0, {"success": False}
    for _ in range(env.max_steps):
        action = expert.act()
        frames.append({"obs": obs, "action": action, "stage": stage, "privileged": privileged_vector(env)})
        obs, info = env.step(expert.executed(action))
        stage = info["stage"]
        if info["success"]:
            tail += 1
        if tail > tail_steps or expert.done:
            break
    return frames, info


def _frame_record(f: dict, cameras) -> dict:
    obs = f["obs"]
    out = {f"observation.images.{c}": obs["images"][c] for c in cameras}
    out.update(
        {f"observation.tactile.{p}": obs["tactile"][p].astype(np.float16) for p in PADS},
        **{
            "observation.state": obs["state"].astype(np.float32),
            "action": f["action"].astype(np.float32),
            "stage": np.int64(f["stage"]),
        },
    )
    if f["privileged"] is not None:
        out[PRIVILEGED_KEY] = f["privileged"]
    return out


_WORKER_ENVS: dict = {}


def _rollout_records(args: tuple, env: TacAuraEnv | None = None) -> tuple[int, list[dict], dict]:
    """One seed -> (seed, frame records, info); a worker process builds its env once per config (the
    task's spec travels with the arguments, so a spawned worker knows tasks registered at run time)."""
    env_cfg, seed, expert_cfg, tail, spec = args
    if spec.name not in task_names():
        register_task(spec)
    if env is None:
        env = _WORKER_ENVS.get(env_cfg)
        if env is None:
            env = _WORKER_ENVS[env_cfg] = TacAuraEnv(env_cfg)
    frames, info = rollout(env, seed, expert_cfg, tail)
    records = [_frame_record(f, env_cfg.cameras) for f in frames] if info["success"] else []
    return seed, records, {"success": info["success"], "latent": info["latent"]}


def _episodes_in_seed_order(env_cfg: EnvConfig, cfg: CollectConfig):
    """Rollouts for seeds cfg.seed, cfg.seed + 1, ... in order (in `workers` processes when > 1), so
    the data set does not depend on the number of workers."""
    seeds = iter(range(cfg.seed, cfg.seed + 100 * cfg.episodes + 100))
    if cfg.workers <= 1:
        env = TacAuraEnv(env_cfg)
        try:
            for seed in seeds:
                yield _rollout_records((env_cfg, seed, cfg.expert_config, cfg.tail_steps, get_task(env_cfg.task)), env)
        finally:
            env.close()
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=cfg.workers, mp_context=mp.get_context("spawn")) as pool:
        while True:
            spec = get_task(env_cfg.task)
            batch = [(env_cfg, next(seeds), cfg.expert_config, cfg.tail_steps, spec) for _ in range(2 * cfg.workers)]
            yield from pool.map(_rollout_records, batch)


def failure_budget(episodes: int, dart_std: float) -> int:
    """Failed seeds a task may have before collection stops as broken: half the episodes asked for, or
    twice as many with DART noise (ours: at dart_std 0.01 about half of the insertion episodes fail,
    measured by `python -m tau.sim.bc`; the perturbation, not the expert, makes them fail)."""
    return max(5, 2 * episodes if dart_std else episodes // 2)


def collect(cfg: CollectConfig) -> Path:
    """Write the data set (or raw recordings); returns its path."""
    if cfg.raw:
        return collect_raw(cfg)
    from datamodules.format import DatasetWriter, tau_features
    from datamodules.stats import StatsMetaWriter

    pairs = [(t, v) for t in cfg.tasks for v in cfg.variants]
    env_cfgs = [cfg.env_config(t, variant=v) for t, v in pairs]
    tact = env_cfgs[0].tactile
    features = tau_features(
        cameras=dict.fromkeys(env_cfgs[0].cameras, (cfg.image_size, cfg.image_size)),
        tactile_shape=(3, tact.height, tact.width),
    )
    if records_privileged(env_cfgs):
        features[PRIVILEGED_KEY] = {
            "dtype": "float32",
            "shape": [PRIVILEGED_DIM],
            "names": None,
            "info": {"layout": [[name, n] for name, n in PRIVILEGED_LAYOUT], "origin_m": WORKSPACE_ORIGIN.tolist()},
        }
    writer = DatasetWriter.create(
        cfg.out,
        fps=int(env_cfgs[0].control_hz),
        features=features,
        robot_type="franka_fr3",
        overwrite=cfg.overwrite,
        meta_writer=StatsMetaWriter(),
    )
    log = {
        "config": asdict(cfg),
        "sim_version": SIM_VERSION,
        "env": {**env_record(env_cfgs[0]), "variant": cfg.variant},
        "episodes": [],
        "failed_seeds": {},
    }
    try:
        for (task, variant), env_cfg in zip(pairs, env_cfgs):
            kept, failed = 0, []
            instruction = get_task(task).instruction
            for seed, records, info in _episodes_in_seed_order(env_cfg, cfg):
                if info["success"]:
                    for rec in records:
                        writer.add_frame(rec, task=instruction)
                    ep = writer.save_episode()
                    log["episodes"].append(
                        {
                            "episode_index": ep,
                            "task": task,
                            "variant": variant,
                            "seed": seed,
                            "length": len(records),
                            "latent": info["latent"],
                        }
                    )
                    kept += 1
                else:
                    failed.append(seed)
                if kept == cfg.episodes:
                    break
                budget = failure_budget(cfg.episodes, cfg.dart_std)
                if len(failed) > budget:
                    raise RuntimeError(
                        f"collect {task} ({variant}): the expert failed on seeds {failed}, more than "
                        f"{budget} for {cfg.episodes} episodes (dart_std={cfg.dart_std})"
                    )
            log["failed_seeds"][task if len(cfg.variants) == 1 else f"{task}/{variant}"] = failed
        return writer.finalize(extra_meta={SIM_RECORD: log})  # the record is part of the atomic write
    except BaseException:
        writer.abort()
        raise


# ------------------------------------------------------------------------------------------- raw
@dataclass(frozen=True)
class RawRates:
    camera_fps: float = 15.0
    tactile_fps: float = 40.0
    joint_hz: float = 100.0
    max_start_offset_s: float = 0.3  # devices start at different times
    jitter_s: float = 0.002  # host timestamp jitter (std)
    epoch_s: float = 5000.0  # host monotonic clock at sim time 0


class RawRecorder:
    """Samples env streams at their native rates from the env's substep hook."""

    def __init__(
        self, env: TacAuraEnv, rng: np.random.Generator, cameras: tuple[str, ...], rates: RawRates = RawRates()
    ):
        self.env, self.rng, self.rates = env, rng, rates
        self.streams = (
            [f"cameras/{c}" for c in cameras]
            + [f"tactile/{p}" for p in PADS]
            + ["robot/joint_state", "robot/leader_joints"]
        )
        period = {
            s: 1.0
            / (
                rates.camera_fps
                if s.startswith("cameras")
                else rates.tactile_fps
                if s.startswith("tactile")
                else rates.joint_hz
            )
            for s in self.streams
        }
        self.period = period
        self.offset = {s: rng.uniform(0, rates.max_start_offset_s) for s in self.streams}
        self.next_t: dict[str, float] | None = None  # set at the first substep (sim time of the episode start)
        self.values = {s: [] for s in self.streams}
        self.stamps = {s: [] for s in self.streams}
        self.action = None

    def __call__(self, env: TacAuraEnv) -> None:
        t = env.data.time
        if self.next_t is None:
            self.next_t = {s: t + o for s, o in self.offset.items()}
        for s in self.streams:
            if t + 1e-9 < self.next_t[s]:
                continue
            self.next_t[s] += self.period[s]
            if s.startswith("cameras"):
                v = env.render(s.split("/")[1])
            elif s.startswith("tactile"):
                v = env.tactile.read()[s.split("/")[1]].astype(np.float16)
            elif s == "robot/joint_state":
                v = env.state()
            else:
                v = np.asarray(env.last_cmd if self.action is None else self.action, np.float32)
            self.values[s].append(v)
            # jitter bounded to 30 % of the period so a stream's stamps stay strictly increasing
            jitter = np.clip(
                self.rates.jitter_s * self.rng.standard_normal(), -0.3 * self.period[s], 0.3 * self.period[s]
            )
            self.stamps[s].append(self.rates.epoch_s + t + jitter)

    def streams_out(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        out = {}
        for s in self.streams:
            out[s] = (np.stack(self.values[s]), np.asarray(self.stamps[s], np.float64))
        return out


RAW_COLLECTOR = "tau.sim.collect"  # the collector named in its episodes' tau_raw_episode.json records


def collect_raw(cfg: CollectConfig) -> Path:
    """Raw recordings of successful expert episodes, added to RAW_DIR (cfg.out) beside what it holds.

    Nothing in RAW_DIR is overwritten or deleted: every episode is written whole (a temp directory
    renamed onto ``<task>_<k>``, k one more than the largest of that task in RAW_DIR or its tasks.json)
    and ``tasks.json`` is merged, not rewritten (``datamodules.raw.add_to_task_table``). Seeds already
    collected into RAW_DIR for a task (the episodes' ``tau_raw_episode.json`` records) are skipped, so
    a second collect adds new demonstrations rather than copies of the first ones.
    """
    from datamodules.errors import DatasetExistsError
    from datamodules.raw import RawEpisodeMeta, add_to_task_table, read_task_table, write_raw_episode

    if cfg.overwrite:
        raise ValueError(
            "CollectConfig.overwrite does not apply with --raw: raw episodes are added to out= beside what it "
            "holds and never replaced; give a new directory for a fresh recording"
        )
    root = Path(cfg.out)
    if root.exists() and not root.is_dir():
        raise DatasetExistsError("out= exists and is not a directory", file=root, expected="a raw directory")
    root.mkdir(parents=True, exist_ok=True)
    read_task_table(root)  # a tasks.json that does not read is refused before anything is collected
    used = _collected_seeds(root)
    if used:
        print(f"{root} holds episodes collected earlier (seeds {dict(sorted(used.items()))}): adding new ones")
    for task in cfg.tasks:
        # the env renders nothing at 10 Hz; the recorder renders each camera at its own 15 FPS clock
        env = TacAuraEnv(cfg.env_config(task, cameras=()))
        env_cams = EnvConfig().cameras
        seed, tried, kept = cfg.seed - 1, 0, 0
        while kept < cfg.episodes and tried < 3 * cfg.episodes + 5:
            seed += 1
            if seed in used.get(task, ()):
                continue  # already in RAW_DIR
            tried += 1
            rec = RawRecorder(env, np.random.default_rng(10_000 + seed), env_cams)
            env.reset(seed)
            expert = make_expert(env, cfg.expert_config, seed)
            env.substep_hook = rec
            tail, info = 0, {"success": False}
            for _ in range(env.max_steps):
                rec.action = expert.act()  # the label; the env executes it plus any DART perturbation
                _, info = env.step(expert.executed(rec.action))
                tail += info["success"]
                if tail > cfg.tail_steps or expert.done:
                    break
            env.substep_hook = None
            if not info["success"]:
                continue
            s = rec.streams_out()
            name = _free_episode_name(root, task)
            meta = RawEpisodeMeta(
                cameras=tuple(env_cams),
                tactile=PADS,
                task=env.instruction,
                latency_s={f"cameras/{c}": 0.03 for c in env_cams} | {f"tactile/{p}": 0.01 for p in PADS},
            )
            write_raw_episode(
                root / name,
                meta,
                cameras={c: s[f"cameras/{c}"] for c in env_cams},
                tactile={p: s[f"tactile/{p}"] for p in PADS},
                joint_state=s["robot/joint_state"],
                leader_joints=s["robot/leader_joints"],
                camera_fps=int(rec.rates.camera_fps),
                record={"collector": RAW_COLLECTOR, "task": task, "seed": seed, "sim_version": SIM_VERSION},
            )
            add_to_task_table(root, {name: env.instruction})  # after each episode: the table never lags behind
            kept += 1
        env.close()
    return root


def _collected_seeds(root: Path) -> dict[str, set[int]]:
    """{task: seeds} of the episodes in root that this collector wrote (their marker's record)."""
    from datamodules.raw import RAW_EPISODE_MARKER

    used: dict[str, set[int]] = {}
    for marker in sorted(root.glob(f"[!.]*/{RAW_EPISODE_MARKER}")):
        try:
            record = json.loads(marker.read_text()).get("record") or {}
        except (OSError, ValueError, AttributeError):
            continue
        if (
            isinstance(record, dict)
            and record.get("collector") == RAW_COLLECTOR
            and isinstance(record.get("seed"), int)
        ):
            used.setdefault(str(record.get("task")), set()).add(record["seed"])
    return used


def _free_episode_name(root: Path, task: str) -> str:
    """``<task>_<k:04d>``, k one more than the largest k of the task among root's entries and tasks.json."""
    from datamodules.raw import read_task_table

    pattern = re.compile(rf"^{re.escape(task)}_(\d{{4,}})$")
    names = [p.name for p in root.iterdir()] + list(read_task_table(root))
    taken = [int(m.group(1)) for n in names if (m := pattern.match(n))]
    return f"{task}_{max(taken, default=-1) + 1:04d}"


# ------------------------------------------------------------------------------- cached default
SIM_RECORD = "tau_sim.json"  # meta/tau_sim.json: the simulator's record, its mark on the sets it collected
_NOT_COMPARED = ("out", "overwrite", "workers")  # do not change what a collection writes


def ensure_dataset(
    root,
    tasks=TASK_NAMES,
    episodes_per_task: int = 10,
    seed: int = 0,
    image_size: int = 64,
    variant: str = "nominal",
    randomization: str = "wide",
    camera_preset: str = "standard",
    workers: int = 1,
    dart_std: float = 0.0,
) -> Path:
    """The embedded default data set: collected once, reused while its parameters match.

    variant, randomization, camera_preset, dart_std: CollectConfig's (the studies' data sets, tau/experiments);
    workers: rollout processes (the data set does not depend on it).

    The parameters and `SIM_VERSION` are stored in meta/tau_sim.json (fields added to CollectConfig
    later compare at their defaults, so an older record still matches). root is collected into only
    if it is missing, empty, or a set the simulator collected (its record is there); anything else
    is refused, naming what is there, and never deleted."""
    from datamodules.errors import DatasetExistsError
    from datamodules.format import why_not_replaceable

    root = Path(root)
    tasks = tuple(tasks) if not isinstance(tasks, str) else (TASK_NAMES if tasks == "all" else tuple(tasks.split(",")))
    cfg = CollectConfig(
        task=",".join(tasks),
        episodes=episodes_per_task,
        out=str(root),
        seed=seed,
        image_size=image_size,
        variant=variant,
        randomization=randomization,
        camera_preset=camera_preset,
        overwrite=True,
        workers=workers,
        dart_std=dart_std,
    )
    record = _read_record(root)
    if record is not None and _same_collection(record, cfg):
        return root
    occupied = root.exists() and (not root.is_dir() or any(root.iterdir()))
    if occupied and not (root / "meta" / SIM_RECORD).is_file():
        what = why_not_replaceable(root) or "it is a data set, but not one the simulator collected"
        raise DatasetExistsError(
            f"data.root is not a data set TacAura-Sim collected (no meta/{SIM_RECORD}); refusing to collect "
            f"into it: {what}. Give an empty or new directory, or train on it with data=tacaura",
            file=root,
        )
    return collect(cfg)


def _read_record(root: Path) -> dict | None:
    """meta/tau_sim.json of a complete set (info.json is written last), or None."""
    if not (root / "meta" / "info.json").is_file():
        return None
    try:
        record = json.loads((root / "meta" / SIM_RECORD).read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) and isinstance(record.get("config"), dict) else None


def _same_collection(record: dict, cfg: CollectConfig) -> bool:
    defaults = {f.name: f.default for f in fields(CollectConfig)}
    stored = {k: v for k, v in {**defaults, **record["config"]}.items() if k not in _NOT_COMPARED}
    wanted = {k: v for k, v in asdict(cfg).items() if k not in _NOT_COMPARED}
    return stored == wanted and record.get("sim_version") == SIM_VERSION


def main(argv: list[str] | None = None) -> Path:
    from tau.sim.cli import parse_kv

    cfg = parse_kv(CollectConfig, sys.argv[1:] if argv is None else argv, flags={"--raw": ("raw", "true")})
    out = collect(cfg)
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    main()
