"""Closed-loop evaluation in TacAura-Sim: stage-wise success rates shaped like the paper's Table 1.

    python eval.py ckpt=PATH tasks=all trials=20 [replan_steps=5 workers=2 variant=nominal|unseen_objects|distractors]
    python eval.py policy=expert tasks=usb_insertion trials=4     # privileged scripted expert
    python eval.py policy=expert_blind                              # the same experts without touch (ladder rung 1)
    python eval.py policy=replay horizon=10 replan_steps=5          # recorded expert actions, open loop (rung 2)
    python eval.py policy=zero                                      # hold still
    python eval.py policy=remote url=ws://127.0.0.1:8000            # through `python -m tau.serve` (tau.serve.client)
    python eval.py -m ckpt=A,B variant=nominal,distractors          # a Hydra multirun (conf/eval.yaml)
    python eval.py compare A/results.json B/results.json            # several models in one table

eval.py is configured by Hydra like train.py; its schema is `EvalConfig` (tau/conf.py builds it from
the fields below), so every field here is a command-line key.

Trial i of every task starts from seed `seed + i` (and, for the generalization variants, object or
distractor set `i % 2`), whatever the policy, so two models meet identical initial states; a
checkpoint's flow noise is drawn from a generator seeded by the same seed, so a run repeats exactly. The
default seeds (100000 + i) are held out: collection starts at seed 0 and skips at most a few
hundred failed seeds.

Action chunks (`ChunkExecutor`): the policy returns a chunk (H, 8); the first `execute_steps` of its
actions may be executed (0 = all H), and it is queried again after `replan_steps` (receding horizon;
0 = when the executed part is used up). `ensemble=act` averages, at every step, the predictions of
all queries that cover it with ACT's weights (temporal ensembling).

Outputs under `out`: results.json (config, env, provenance = command, git commit, machine, wall
time; per-task stage rates and failure reasons; per-trial records with the failure reason, the
task's metrics and traces such as the stamp force and the wiping coverage), results.csv (one row
per model, columns task/stage + avg), videos/<task>_trial<k>.mp4 for the first `videos` trials of
each task (cameras beside both tactile maps). The terminal gets rich tables.
"""

from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import math
import os
import platform
import subprocess
import sys
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from tau.sim.gl import use_headless_gl
from tau.sim.registry import VARIANTS, get_task, parse_tasks

POLICIES = ("auto", "ckpt", "expert", "expert_blind", "replay", "zero", "remote", "bc")
ENSEMBLES = ("none", "act")
# ACT's temporal-ensembling weight exponent m in w_i = exp(-m * i), i = 0 the oldest prediction
# (Zhao et al. 2023, "Learning Fine-Grained Bimanual Manipulation with Low-Cost Hardware", Sec. III-C;
# upstream: m = 0.01 in their code and LeRobot's `temporal_ensemble_coeff`).
ACT_ENSEMBLE_COEFF = 0.01


@dataclass(frozen=True)
class EvalConfig:
    """Args:
    ckpt: checkpoint for `tau.policy.load_policy`: an inference checkpoint directory (model.safetensors +
        config.json) or a run directory (policy=ckpt; policy=auto picks it when given, else the newest
        outputs/train/**/checkpoints/*/ of this working directory).
    trust_pickle: allow a Lightning .ckpt that is a full pickle (only for files of a trusted origin).
    policy: auto | ckpt | expert | expert_blind | replay | zero | remote (a policy server at `url`,
        ws://HOST:PORT: tau.serve.client.RemotePolicy). expert: the privileged scripted expert;
        expert_blind: the same without touch (insertion keeps the pre-slip in-hand pose, press/wipe use a
        fixed depth); replay: the expert's actions recorded on a twin env from the same seed, returned as
        chunks of `horizon` from the query step (what a perfect imitation of the data would predict);
        bc: the privileged MLP regressor of ladder rung 3b at `ckpt` (`python -m tau.sim.bc`).
    expert_noise: the experts' noise (ExpertConfig) for expert, expert_blind and the replay's recording
        (data sets are collected with it on).
    horizon: chunk length H of the replay policy (a checkpoint predicts its own H).
    tasks: "all" (every registered task) or a comma list; trials per task; seed of trial 0.
    replan_steps: re-plan after this many executed actions (receding horizon; 0 = the whole executed chunk).
    execute_steps: executed chunk length, the leading actions of each chunk that are used (0 = all H).
    ensemble: none | act (temporal ensembling, ACT); ensemble_coeff: its m (ACT: 0.01).
    randomization, camera_preset: env options (EnvConfig); "" = the policy's training data's when the
        policy declares them (`sim_env`), else the env defaults (wide, standard).
    workers: parallel rollout processes (0 = in this process).
    videos: rollouts saved per task; image_size: camera resolution rendered for the policy (0 = the
        checkpoint's training resolution, which is also what `data=sim` collects at; 128 for the
        privileged policies).
    traces: keep the tasks' time series (stamp force, wiping coverage, insertion depth) per trial.
    name: the model's row label (default: the policy or checkpoint name).
    noise_scale: policy=ckpt only: the flow's starting noise is noise_scale * N(0, I) (ours; 1 = the
        distribution it was trained from, as openpi samples; 0 = start from zero, a deterministic chunk
        per observation). The draw comes from a generator seeded by the trial's seed, so an evaluation
        repeats exactly.
    codec_roundtrip: policy=ckpt only: each camera frame the policy reads is first encoded and decoded
        with the data sets' video codec (`datamodules.video.VideoConfig`: h264, crf 18, yuv420p; a keyframe,
        as every second training frame is), so it sees what its training frames looked like rather than the
        env's raw render (ours: a train/test match diagnostic; the videos and the outcome are the env's).
    object_error_mm: policy=bc only: the MLP reads the object's position displaced by this many mm in the
        table plane, a direction per trial from its seed (ours: the perception-error budget of ladder rung
        3b, `tau.sim.bc_policy.BCPolicy`; 0 = the true state). object_noise_mm: policy=bc only: on top, a
        fresh Gaussian error in the table plane at every query, RMS this many mm (seeded by the trial).
    """

    ckpt: str = ""
    trust_pickle: bool = False
    policy: str = "auto"
    expert_noise: bool = False
    horizon: int = 10
    tasks: str = "all"
    trials: int = 20
    seed: int = 100_000
    variant: str = "nominal"
    replan_steps: int = 5
    execute_steps: int = 0
    ensemble: str = "none"
    ensemble_coeff: float = ACT_ENSEMBLE_COEFF
    randomization: str = ""
    camera_preset: str = ""
    workers: int = 2
    videos: int = 2
    image_size: int = 0
    traces: bool = True
    device: str = "cpu"
    out: str = "outputs/eval"
    name: str = ""
    max_steps: int = 0  # 0 = each task's default
    url: str = ""
    noise_scale: float = 1.0
    codec_roundtrip: bool = False
    object_error_mm: float = 0.0
    object_noise_mm: float = 0.0

    def __post_init__(self):
        if self.policy not in POLICIES:
            raise ValueError(f"EvalConfig.policy={self.policy!r}; expected one of {POLICIES}")
        if self.policy in ("ckpt", "bc") and not self.ckpt:
            raise ValueError(f"EvalConfig: policy={self.policy} needs ckpt=PATH")
        if self.noise_scale < 0 or (self.noise_scale != 1.0 and self.policy not in ("auto", "ckpt")):
            raise ValueError(
                f"EvalConfig.noise_scale={self.noise_scale}: expected >= 0, and only with policy=ckpt "
                f"(a flow-matching checkpoint); got policy={self.policy}"
            )
        if self.codec_roundtrip and self.policy not in ("auto", "ckpt"):
            raise ValueError(f"EvalConfig.codec_roundtrip=true: only with policy=ckpt; got policy={self.policy}")
        for name in ("object_error_mm", "object_noise_mm"):
            mm = getattr(self, name)
            if mm and self.policy != "bc":
                raise ValueError(f"EvalConfig.{name}={mm}: only with policy=bc; got {self.policy}")
            if not (math.isfinite(mm) and mm >= 0):
                raise ValueError(f"EvalConfig.{name}={mm}; expected a finite value >= 0 (mm)")
        if self.policy == "remote" and not self.url:
            raise ValueError("EvalConfig: policy=remote needs url=ws://HOST:PORT (a `python -m tau.serve` server)")
        if self.variant not in VARIANTS:
            raise ValueError(f"EvalConfig.variant={self.variant!r}; expected one of {VARIANTS}")
        if self.ensemble not in ENSEMBLES:
            raise ValueError(f"EvalConfig.ensemble={self.ensemble!r}; expected one of {ENSEMBLES}")
        counts = dict(
            replan_steps=self.replan_steps,
            execute_steps=self.execute_steps,
            workers=self.workers,
            videos=self.videos,
            image_size=self.image_size,
            max_steps=self.max_steps,
        )
        if self.trials < 1 or self.horizon < 1 or min(counts.values()) < 0 or self.ensemble_coeff < 0:
            raise ValueError(
                f"EvalConfig: trials={self.trials} and horizon={self.horizon} must be >= 1, ensemble_coeff="
                f"{self.ensemble_coeff} and {counts} >= 0"
            )
        if self.execute_steps and self.replan_steps > self.execute_steps:
            raise ValueError(
                f"EvalConfig: replan_steps={self.replan_steps} > execute_steps={self.execute_steps}: the policy "
                "would run out of actions before re-planning"
            )
        from tau.sim.env import EnvConfig

        for t in self.task_list:  # unknown tasks (with a did-you-mean) and bad env options fail here
            EnvConfig(task=t, variant=self.variant, **{k: v for k, v in self.env_overrides().items() if v})

    @property
    def task_list(self) -> tuple[str, ...]:
        return parse_tasks(self.tasks)

    def env_overrides(self) -> dict[str, str]:
        return {"randomization": self.randomization, "camera_preset": self.camera_preset}


AUTO_CHECKPOINTS = "outputs/train/**/checkpoints/*/config.json"  # inference checkpoints of train.py runs


def resolve(cfg: EvalConfig) -> EvalConfig:
    """policy=auto -> ckpt (given, or the newest inference checkpoint of outputs/train/); the checkpoint is
    read (config and model spec) here, so a wrong path fails before any worker starts."""
    if cfg.policy not in ("auto", "ckpt"):
        return cfg
    ckpt = cfg.ckpt
    if not ckpt:
        found = sorted(Path().glob(AUTO_CHECKPOINTS), key=lambda p: p.stat().st_mtime)
        if not found:
            raise FileNotFoundError(
                f"eval: no ckpt=PATH given and no {AUTO_CHECKPOINTS} found; train first "
                "(python train.py) or pass policy=expert|expert_blind|replay|zero"
            )
        ckpt = str(found[-1].parent)
        print(f"eval: using the newest checkpoint {ckpt}")
    from tau.policy import check_checkpoint

    check_checkpoint(ckpt, trust_pickle=cfg.trust_pickle)
    return EvalConfig(**{**asdict(cfg), "policy": "ckpt", "ckpt": ckpt})


# ------------------------------------------------------------------------------- chunk execution
class ChunkExecutor:
    """One action per control step from the policy's chunks (see the module docstring).

    Without ensembling: a chunk queried at step q is executed for steps q .. q + n - 1 with
    n = min(execute_steps or H, replan_steps or H, H), then the policy is queried again.
    With ensemble="act": the policy is queried every `replan_steps` (ACT queries every step, = 1); a chunk
    queried at q predicts steps q .. q + e - 1 (e = execute_steps or H) and the action at t is
    sum_i w_i a_i / sum_i w_i over the predictions for t, oldest first, w_i = exp(-m i).
    """

    def __init__(self, replan_steps: int, execute_steps: int = 0, ensemble: str = "none", coeff: float = 0.01):
        if ensemble not in ENSEMBLES:
            raise ValueError(f"ChunkExecutor: ensemble={ensemble!r}, expected one of {ENSEMBLES}")
        self.replan_steps, self.execute_steps, self.ensemble, self.coeff = replan_steps, execute_steps, ensemble, coeff
        self.reset()

    @classmethod
    def from_config(cls, cfg: EvalConfig) -> ChunkExecutor:
        return cls(cfg.replan_steps, cfg.execute_steps, cfg.ensemble, cfg.ensemble_coeff)

    def reset(self) -> None:
        self.chunks: list[tuple[int, np.ndarray]] = []  # (query step, (n, A) usable actions), oldest first

    def _usable(self, chunk: np.ndarray) -> int:
        n = len(chunk) if not self.execute_steps else min(self.execute_steps, len(chunk))
        if self.ensemble == "none" and self.replan_steps:
            n = min(n, self.replan_steps)
        return n

    def needs_query(self, t: int) -> bool:
        if not self.chunks:
            return True
        last_q, last = self.chunks[-1]
        if self.ensemble == "act" and self.replan_steps and t - last_q >= self.replan_steps:
            return True
        return t - last_q >= len(last)

    def add(self, t: int, chunk: np.ndarray) -> None:
        chunk = np.asarray(chunk, np.float32)
        if chunk.ndim != 2 or len(chunk) == 0 or not np.all(np.isfinite(chunk)):
            raise ValueError(f"policy chunk at step {t}: expected finite (H >= 1, A); got {chunk.shape}")
        self.chunks.append((t, chunk[: self._usable(chunk)]))
        self.chunks = [(q, c) for q, c in self.chunks if t - q < len(c)]  # drop chunks that end before t

    def action(self, t: int) -> np.ndarray:
        preds = [c[t - q] for q, c in self.chunks if 0 <= t - q < len(c)]  # oldest first
        if not preds:
            raise RuntimeError(f"ChunkExecutor: no prediction covers step {t}; query first (needs_query)")
        if self.ensemble == "none":
            return preds[-1]
        w = np.exp(-self.coeff * np.arange(len(preds)))  # w_0: the oldest prediction
        return (w[:, None] * np.stack(preds)).sum(0) / w.sum()


# ------------------------------------------------------------------------------------- policies
class _ExpertPolicy:
    """The privileged scripted expert (or its touch-blind variant) behind the policy interface."""

    action_horizon = 1
    reads_images = False  # privileged: the env renders cameras only for the videos

    def __init__(self, blind: bool = False, noise: bool = False):
        self.blind, self.noise = blind, noise

    def bind(self, env, seed: int) -> None:
        from tau.sim.experts import ExpertConfig
        from tau.sim.registry import make_expert

        self.expert = make_expert(env, ExpertConfig(noise=self.noise), seed, blind=self.blind)

    def predict_action(self, obs: dict) -> np.ndarray:
        return self.expert.act()[None]


class _ReplayPolicy:
    """The expert's actions, recorded as `collect` records them (float32, from the same seed on a twin
    env without cameras), returned open loop as chunks of `horizon` from the query step: the
    prediction of a policy that imitates the data perfectly. Past the recording's end the last action
    repeats (a data set's chunks are padded the same way)."""

    reads_images = False

    def __init__(self, horizon: int, noise: bool = False):
        self.action_horizon, self.noise = horizon, noise

    def bind(self, env, seed: int) -> None:
        from tau.sim.collect import rollout
        from tau.sim.env import TacAuraEnv
        from tau.sim.experts import ExpertConfig

        twin = TacAuraEnv(dataclasses.replace(env.cfg, cameras=()))
        frames, _ = rollout(twin, seed, ExpertConfig(noise=self.noise), tail_steps=0)
        twin.close()
        self.actions = np.stack([f["action"] for f in frames]).astype(np.float32)  # (T, 8)
        self.env = env

    def predict_action(self, obs: dict) -> np.ndarray:
        t = self.env.t_step  # the query step (a privileged policy may read the env's clock)
        idx = np.minimum(np.arange(t, t + self.action_horizon), len(self.actions) - 1)
        return self.actions[idx]  # (H, 8)


class _ZeroPolicy:
    """Holds the current joint state with the gripper open: the do-nothing baseline."""

    action_horizon = 1
    reads_images = False

    def bind(self, env, seed: int) -> None:
        pass

    def predict_action(self, obs: dict) -> np.ndarray:
        a = np.asarray(obs["state"], np.float32).copy()
        a[7] = 0.08
        return a[None]


class _CkptPolicy:
    def __init__(
        self,
        ckpt: str,
        device: str,
        trust_pickle: bool = False,
        noise_scale: float = 1.0,
        codec_roundtrip: bool = False,
    ):
        try:
            from tau.policy import load_policy
        except ImportError as e:
            raise ImportError(
                f"eval: policy=ckpt needs tau.policy.load_policy ({e}); use policy=expert|replay|zero "
                "to evaluate without a trained model"
            ) from e

        self.policy = load_policy(ckpt, device=device, trust_pickle=trust_pickle)
        self.action_horizon = getattr(self.policy, "action_horizon", None)
        self.cameras = tuple(getattr(self.policy, "cameras", ()) or ())
        self.image_size = getattr(self.policy, "image_size", None)
        # the training set's env record (tau.sim.collect.read_env_record) when the checkpoint carries it
        self.sim_env = getattr(self.policy, "sim_env", None)
        # an analysis model (model=privileged, ladder rung 3) reads the env's object state, and no image
        self.reads_privileged = "privileged" in getattr(self.policy, "input_keys", ())
        self.reads_images = bool(self.cameras) or not self.reads_privileged
        self.noise_scale = noise_scale
        self.codec_roundtrip = codec_roundtrip

    def bind(self, env, seed: int) -> None:
        import torch

        self.policy.reset()
        self.env = env
        self.generator = torch.Generator().manual_seed(seed)

    def noise(self):
        """The flow's starting noise (1, H, A): noise_scale x N(0, I) from the trial's generator, so a trial's
        actions are the same run after run (the global torch RNG is seeded from entropy per process).
        None for a model that declares no noise (`noise_shape`; a seam model need not be a flow)."""
        import torch

        model = self.policy.model
        if not hasattr(model, "noise_shape") or getattr(model, "regression", False):
            if self.noise_scale != 1.0:
                raise ValueError(
                    f"eval: noise_scale={self.noise_scale} needs a flow model; {type(model).__name__} has no "
                    "noise_shape or is deterministic (action_head=regression)"
                )
            return None
        shape = model.noise_shape(1)
        return self.noise_scale * torch.randn(shape, generator=self.generator).to(self.policy.device)

    def _frame(self, frame: np.ndarray) -> np.ndarray:
        if not self.codec_roundtrip:
            return frame
        from datamodules.video import codec_roundtrip

        return codec_roundtrip(np.asarray(frame, np.uint8))

    def predict_action(self, obs: dict) -> np.ndarray:
        if self.cameras:
            obs = {**obs, "images": {c: self._frame(obs["images"][c]) for c in self.cameras}}
        if self.reads_privileged:
            from tau.sim.collect import privileged_vector

            obs = {**obs, "privileged": privileged_vector(self.env)}
        return np.asarray(self.policy.predict_action(obs, noise=self.noise()), np.float32)


def build_policy(cfg: EvalConfig):
    if cfg.policy == "ckpt":
        return _CkptPolicy(cfg.ckpt, cfg.device, cfg.trust_pickle, cfg.noise_scale, cfg.codec_roundtrip)
    if cfg.policy == "bc":
        from tau.sim.bc_policy import BCPolicy

        return BCPolicy(cfg.ckpt, cfg.object_error_mm, cfg.object_noise_mm)
    if cfg.policy == "remote":
        from tau.serve.client import RemotePolicy

        return RemotePolicy(cfg.url)
    if cfg.policy in ("expert", "expert_blind"):
        return _ExpertPolicy(blind=cfg.policy == "expert_blind", noise=cfg.expert_noise)
    if cfg.policy == "replay":
        return _ReplayPolicy(cfg.horizon, noise=cfg.expert_noise)
    return _ZeroPolicy()


# ------------------------------------------------------------------------------------- rollouts
def run_trial(
    env, policy, seed: int, executor: ChunkExecutor, record_video: bool = False, traces: bool = True
) -> tuple[dict, list]:
    from tau.sim.video import mosaic

    obs = env.reset(seed)
    policy.bind(env, seed)
    executor.reset()
    frames, info = [], {"stages": (False, False, False), "success": False}
    steps = 0
    for steps in range(1, env.max_steps + 1):
        t = steps - 1
        if record_video:
            frames.append(mosaic(obs, info["stages"]))
        if executor.needs_query(t):
            executor.add(t, np.asarray(policy.predict_action(obs), np.float32).reshape(-1, 8))
        obs, info = env.step(executor.action(t))
        if info["success"]:
            break
    if record_video:
        frames.append(mosaic(obs, info["stages"]))
    return trial_record(env, info, steps, traces), frames


def trial_record(env, info: dict, steps: int, traces: bool = True) -> dict:
    """Stages, the failure reason (registry `failures`; "" on success), the task's metrics and traces."""
    stages = tuple(bool(s) for s in info["stages"])
    failure = "" if info["success"] else env.task.failure_reason(env.data, stages)
    if failure not in ("", *env.spec.failures):
        raise ValueError(f"task {env.spec.name}: failure reason {failure!r} is not one of {list(env.spec.failures)}")
    rec = {
        "stages": list(stages),
        "success": bool(info["success"]),
        "steps": steps,
        "failure": failure,
        "metrics": env.task.metrics(env.data),
        "latent": info.get("latent", {}),
    }
    if traces:
        rec["traces"] = {
            k: {"hz": env.task.trace_hz[k], "values": [round(v, 3) for v in vals]} for k, vals in env.task.trace.items()
        }
    return rec


def render_size(cfg: EvalConfig, policy) -> int:
    """cfg.image_size, else the checkpoint's training resolution, else the env's default (privileged policies)."""
    from tau.sim.env import EnvConfig

    return cfg.image_size or getattr(policy, "image_size", None) or EnvConfig.image_size


def env_options(cfg: EvalConfig, policy) -> dict[str, str]:
    """randomization / camera_preset: cfg's if given, else the policy's training data's, else the env defaults."""
    from tau.sim.env import EnvConfig

    trained = getattr(policy, "sim_env", None) or {}
    out = {}
    for key, given in cfg.env_overrides().items():
        out[key] = given or trained.get(key) or getattr(EnvConfig, key)
        if given and key in trained and trained[key] != given:
            print(f"eval: {key}={given} differs from the policy's training data ({trained[key]})")
    return out


def make_env(cfg: EvalConfig, policy, task: str, variant_index: int = 0, videos: bool = False):
    """The env a policy is evaluated in: its cameras, resolution and training env (`env_options`)."""
    from tau.sim.env import EnvConfig, TacAuraEnv

    cameras = tuple(getattr(policy, "cameras", ())) or EnvConfig.cameras  # render only what the policy reads
    if not getattr(policy, "reads_images", True) and not videos:
        cameras = ()  # a privileged policy without videos: no rendering (the outcome does not depend on it)
    return TacAuraEnv(
        EnvConfig(
            task=task,
            variant=cfg.variant,
            variant_index=variant_index,
            image_size=render_size(cfg, policy),
            cameras=cameras,
            max_steps=cfg.max_steps or None,
            **env_options(cfg, policy),
        )
    )


def _worker(job: dict) -> list[dict]:
    use_headless_gl()  # a spawned worker: before mujoco is first imported
    if job["cfg"]["policy"] in ("ckpt", "bc"):  # one thread per worker process (the experts need no torch)
        import torch

        torch.set_num_threads(1)
    from tau.sim.registry import register_task, task_names
    from tau.sim.video import write_video

    if job["spec"].name not in task_names():
        register_task(job["spec"])
    cfg = EvalConfig(**job["cfg"])
    policy = build_policy(cfg)
    videos = any(t < cfg.videos for t in job["trials"])
    env = make_env(cfg, policy, job["task"], job["variant_index"], videos=videos)
    executor = ChunkExecutor.from_config(cfg)
    out = []
    for trial in job["trials"]:
        seed = cfg.seed + trial
        t0 = time.time()
        rec, frames = run_trial(env, policy, seed, executor, record_video=trial < cfg.videos, traces=cfg.traces)
        rec.update(
            task=job["task"],
            trial=trial,
            seed=seed,
            variant_index=job["variant_index"],
            wall_s=round(time.time() - t0, 2),
        )
        if frames:
            rec["video"] = str(write_video(Path(cfg.out) / "videos" / f"{job['task']}_trial{trial}.mp4", frames))
        out.append(rec)
    env.close()
    return out


def make_jobs(cfg: EvalConfig) -> list[dict]:
    """Trials grouped per (task, variant set) and split into chunks so every worker stays busy."""
    jobs = []
    n_chunks = max(1, cfg.workers)
    for task in cfg.task_list:
        for vi in (0, 1) if cfg.variant != "nominal" else (0,):
            trials = [t for t in range(cfg.trials) if cfg.variant == "nominal" or t % 2 == vi]
            for k in range(n_chunks):
                part = trials[k::n_chunks]
                if part:  # the spec travels with the job: a spawned worker knows tasks registered at run time
                    job = {
                        "cfg": asdict(cfg),
                        "task": task,
                        "spec": get_task(task),
                        "variant_index": vi,
                        "trials": part,
                    }
                    jobs.append(job)
    return jobs


def evaluate(cfg: EvalConfig, command: str | None = None) -> dict:
    t0 = time.time()
    prov = provenance(command)  # the code's commit as the run starts
    cfg = resolve(cfg)
    jobs = make_jobs(cfg)
    records: list[dict] = []
    if cfg.workers == 0:
        for job in jobs:
            records += _worker(job)
    else:
        import multiprocessing as mp

        with ProcessPoolExecutor(max_workers=cfg.workers, mp_context=mp.get_context("spawn")) as pool:
            for part in pool.map(_worker, jobs):
                records += part
    records.sort(key=lambda r: (cfg.task_list.index(r["task"]), r["trial"]))
    result = summarize(cfg, records)
    result["provenance"] = {**prov, "wall_s": round(time.time() - t0, 1), "finished": provenance()["finished"]}
    return result


def summarize(cfg: EvalConfig, records: list[dict]) -> dict:
    per_task = {}
    for task in cfg.task_list:
        spec = get_task(task)
        rs = [r for r in records if r["task"] == task]
        rates = [100.0 * float(np.mean([r["stages"][k] for r in rs])) for k in range(3)]
        failures = Counter(r["failure"] for r in rs if r.get("failure"))
        metrics = sorted({k for r in rs for k in r.get("metrics", {})})
        per_task[task] = {
            "display": spec.display,
            "stage_names": list(spec.stage_names),
            "rates": rates,
            "n": len(rs),
            "failures": dict(failures.most_common()),
            "metrics_mean": {k: _mean([r["metrics"].get(k) for r in rs]) for k in metrics},
        }
    avg = float(np.mean([v["rates"][2] for v in per_task.values()]))
    name = cfg.name or (Path(cfg.ckpt).stem if cfg.policy == "ckpt" else cfg.policy)
    return {"name": name, "config": asdict(cfg), "per_task": per_task, "avg": avg, "trials": records}


def _mean(values: list) -> float | None:
    """Mean over the trials that measured the metric (None where no trial did)."""
    vals = [v for v in values if v is not None]
    return round(float(np.mean(vals)), 3) if vals else None


def provenance(command: str | None = None, wall_s: float | None = None) -> dict:
    """What reproduces a result: the command, the code's git commit, the machine, the wall time."""
    repo = Path(__file__).resolve().parents[2]

    def git(*args: str) -> str:
        try:
            return subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    commit = git("rev-parse", "HEAD")
    if commit and git("status", "--porcelain", "--untracked-files=no"):
        commit += "-dirty"
    cpu = ""
    with contextlib.suppress(OSError):
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        cpu = next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("model name")), "")
    return {
        "command": command if command is not None else " ".join(["python", *sys.argv]),
        "git_commit": commit or "unknown",
        "machine": {
            "platform": platform.platform(),
            "cpu": cpu or platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count(),
        },
        "wall_s": None if wall_s is None else round(wall_s, 1),
        "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def write_results(result: dict, out: str | Path) -> tuple[Path, Path]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    js = out / "results.json"
    _atomic_write(js, json.dumps(result, indent=1) + "\n")
    cs = out / "results.csv"
    header, row = ["model"], [result["name"]]
    for task, v in result["per_task"].items():
        for s, r in zip(v["stage_names"], v["rates"]):
            header.append(f"{task}/{s}")
            row.append(f"{r:.1f}")
    header.append("avg")
    row.append(f"{result['avg']:.2f}")
    import io

    buf = io.StringIO()
    csv.writer(buf).writerows([header, row])
    _atomic_write(cs, buf.getvalue())
    return js, cs


def print_table(*results: dict) -> None:
    """One row per result (model), columns as in the paper's Table 1; results must share the tasks.
    Below it, each result's failure reasons per task."""
    from rich.console import Console
    from rich.table import Table

    first = results[0]
    title = f"TacAura-Sim success rates (%) — variant {first['config']['variant']}, {first['config']['trials']} trials"
    table = Table(title=title)
    table.add_column("Model / Task")
    for task, v in first["per_task"].items():
        table.add_column(f"{v.get('display', task)}\n{' / '.join(v['stage_names'])}", justify="center")
    table.add_column("Avg.", justify="center")
    for result in results:
        if list(result["per_task"]) != list(first["per_task"]):
            raise ValueError(
                f"print_table: {result['name']} has tasks {list(result['per_task'])}, "
                f"expected {list(first['per_task'])}"
            )
        cells = [" / ".join(f"{r:.0f}" for r in v["rates"]) for v in result["per_task"].values()]
        table.add_row(result["name"], *cells, f"{result['avg']:.2f}")
    console = Console(width=max(Console().width, 150))
    console.print(table)
    reasons = Table(title="Failure reasons (trials)")
    reasons.add_column("Model / Task")
    for task, v in first["per_task"].items():
        reasons.add_column(v.get("display", task))
    for result in results:
        cells = [
            ", ".join(f"{k} {n}" for k, n in v.get("failures", {}).items()) or "—" for v in result["per_task"].values()
        ]
        reasons.add_row(result["name"], *cells)
    console.print(reasons)


def compare(paths: list[str]) -> None:
    """`python -m tau.sim.evaluate compare A/results.json B/results.json`: both rows in one table."""
    print_table(*[json.loads(Path(p).read_text()) for p in paths])


def run(cfg: EvalConfig, command: str | None = None) -> dict:
    """Evaluate, write results.json / results.csv under cfg.out and print the table."""
    result = evaluate(cfg, command=command)
    js, cs = write_results(result, cfg.out)
    print_table(result)
    print(f"wrote {js} and {cs}")
    return result


def main(argv: list[str] | None = None) -> dict | None:
    """`python -m tau.sim.evaluate compare A B`; any other command line goes to eval.py's Hydra entry."""
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "compare":
        compare(argv[1:])
        return {}
    from tau.eval import cli

    return cli(argv)


if __name__ == "__main__":
    main()
