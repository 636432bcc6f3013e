"""A trained policy under the expert's control (teacher forcing): how its chunks and its feedback on the
joint state compare with the expert's, on held-out seeds. A ladder diagnostic (issue 14): it separates
"the policy predicts the demonstrations badly where the expert goes" from "the policy predicts them
well there and still fails closed loop".

    python -m tau.sim.probe ckpt=PATH [policy=ckpt|bc|zero tasks=all episodes=5 every=5 name=NAME out=DIR]
    python -m tau.sim.probe table [out=DIR]      # -> <out>/probe.md from every <out>/*/probe.json

The scripted expert drives the env as collection does (its label executed with `dart_std` execution
noise, `tau.sim.experts.ExpertConfig`); the policy is queried on the live observation at every
`every`-th step and nothing it predicts is executed. Two measurements per task:

- chunk fit (episodes the expert completes, queries whose whole chunk lies inside the episode): for chunk
  index k, the expert's lead a[t+k] - q[t] (joint targets minus the joint state at the query) against
  the predicted one: the RMS of each, the RMS error, the least-squares slope (predicted on expert) and
  their correlation, over the 7 joints; the first action's gripper error.
- object gain (frames before the first stage, the object at rest): d(last predicted joint target) /
  d(object position), the object moved `object_eps` m along the table's x and y in the simulator and the
  cameras re-rendered, the joint state kept. It asks whether the policy's reach follows the object it
  sees: a policy that ignores its images (or reads the object only through the joint state, which
  follows the expert's approach) has a gain near 0; rung 3b's MLP reads the object's position directly,
  and its gain on the same frames (the expert and its DART noise are seeded) is the reference.
- feedback gain: d(first predicted joint target) / d(joint state), by forward differences of `eps`
  rad per joint, once applied to the simulator (joint state, privileged vector and re-rendered
  cameras consistent: what closed loop feeds back) and once to the state input only (how much the
  policy reads its proprioception). The expert's label does not depend on the executed DART deviation
  (it follows its own plan), so a policy that copies its joint state (gain 1) does not correct the
  deviations it makes; the simulator gain shows how much of each deviation the policy keeps.

A flow policy's noise is re-drawn from the same seed for the base and each perturbed query, so the
differences are the policy's, not the sampler's. Writes <out>/<name>/probe.json (config, provenance,
per task); prints a table.
Legend: H chunk length, k chunk index, q joint state (7), a joint targets (7) + gripper width.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from tau.sim.registry import parse_tasks

NUM_JOINTS = 7
CHUNK_INDICES = (0, 1, 2, 4, 9)  # the chunk indices reported (those < H)


@dataclass(frozen=True)
class ProbeConfig:
    """Args:
    policy, ckpt: as eval.py (`ckpt` a τ checkpoint, `bc` a tau.sim.bc MLP, `zero` holds its state).
    tasks: "all" or a comma list. episodes: held-out seeds seed .. seed + episodes - 1 per task.
    every: query the policy every this many control steps. eps: the joint perturbation (rad).
    dart_std: the expert's execution noise while it drives (the recipe's DART rows: 0.01).
    noise_scale: a flow policy's starting noise, as eval.py's (0: the deterministic sample).
    randomization: the env's placement ranges, as eval.py's ("" = the policy's training data's).
    name, out: results go to <out>/<name>/probe.json.
    """

    policy: str = "ckpt"
    ckpt: str = ""
    tasks: str = "all"
    episodes: int = 5
    seed: int = 100_000
    every: int = 5
    eps: float = 0.02
    object_eps: float = 0.01
    dart_std: float = 0.01
    noise_scale: float = 1.0
    randomization: str = ""
    device: str = "cpu"
    name: str = "probe"
    out: str = "results/sim/ladder/probe"

    def __post_init__(self) -> None:
        if self.policy not in ("ckpt", "bc", "zero"):
            raise ValueError(f"probe: policy={self.policy!r}; expected ckpt, bc or zero")
        if self.policy != "zero" and not self.ckpt:
            raise ValueError(f"probe: policy={self.policy} needs ckpt=PATH")
        if self.episodes < 1 or self.every < 1 or self.eps <= 0 or self.object_eps <= 0 or self.dart_std < 0:
            raise ValueError(
                f"probe: episodes={self.episodes}, every={self.every} must be >= 1, eps={self.eps} and "
                f"object_eps={self.object_eps} > 0, "
                f"dart_std={self.dart_std} >= 0"
            )
        parse_tasks(self.tasks)


@dataclass(frozen=True)
class ProbeTableConfig:
    out: str = ProbeConfig.out


def _predict(policy, obs: dict, seed: int) -> np.ndarray:
    """(H, 8) chunk; a flow policy's noise from `seed`, so repeated queries differ only by their input."""
    generator = getattr(policy, "generator", None)
    if generator is not None:
        generator.manual_seed(seed)
    return np.asarray(policy.predict_action(obs), np.float32).reshape(-1, 8)


def _gains(env, policy, obs: dict, base: np.ndarray, eps: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(7, 7) Jacobians of the first joint target on the joint state: simulator-consistent, state input only."""
    import mujoco

    sim, state_only = np.zeros((NUM_JOINTS, NUM_JOINTS)), np.zeros((NUM_JOINTS, NUM_JOINTS))
    saved = env.data.qpos.copy()
    for j in range(NUM_JOINTS):
        env.data.qpos[env.arm_qadr[j]] += eps
        mujoco.mj_forward(env.model, env.data)
        sim[:, j] = (_predict(policy, env.observe(), seed)[0, :NUM_JOINTS] - base[0, :NUM_JOINTS]) / eps
        env.data.qpos[:] = saved
        mujoco.mj_forward(env.model, env.data)
        state = np.array(obs["state"], np.float32)
        state[j] += eps
        shifted = _predict(policy, {**obs, "state": state}, seed)
        state_only[:, j] = (shifted[0, :NUM_JOINTS] - base[0, :NUM_JOINTS]) / eps
    return sim, state_only


def _object_gain(env, policy, base: np.ndarray, eps: float, seed: int) -> np.ndarray:
    """(7, 2) Jacobian of the last predicted joint target on the object's table-plane position (rad / m)."""
    import mujoco

    jac = np.zeros((NUM_JOINTS, 2))
    saved = env.data.qpos.copy()
    for axis in range(2):
        env.data.qpos[env.task.obj_qadr + axis] += eps
        mujoco.mj_forward(env.model, env.data)
        jac[:, axis] = (_predict(policy, env.observe(), seed)[-1, :NUM_JOINTS] - base[-1, :NUM_JOINTS]) / eps
        env.data.qpos[:] = saved
        mujoco.mj_forward(env.model, env.data)
    return jac


def probe_episode(env, policy, seed: int, cfg: ProbeConfig) -> dict:
    """One expert episode with the policy queried alongside; the raw arrays of the measurements."""
    from tau.sim.experts import ExpertConfig
    from tau.sim.registry import make_expert

    obs = env.reset(seed)
    policy.bind(env, seed)
    expert = make_expert(env, ExpertConfig(dart_std=cfg.dart_std), seed)
    q, labels, preds, gains, object_gains = [], [], {}, [], []
    info = {"success": False}
    for t in range(env.max_steps):
        label = expert.act()
        if t % cfg.every == 0:
            chunk = _predict(policy, obs, seed + t)
            preds[t] = chunk
            gains.append(_gains(env, policy, obs, chunk, cfg.eps, seed + t))
            if not env.stages[0]:  # before the grasp / pick: the object rests where the cameras show it
                object_gains.append(_object_gain(env, policy, chunk, cfg.object_eps, seed + t))
        q.append(np.asarray(obs["state"][:NUM_JOINTS], np.float32))
        labels.append(np.asarray(label, np.float32))
        obs, info = env.step(expert.executed(label))
        if info["success"]:
            break
    return {
        "success": bool(info["success"]),
        "q": np.array(q),
        "labels": np.array(labels),
        "preds": preds,
        "gains": gains,
        "object_gains": object_gains,
    }


def _fit(pred: np.ndarray, label: np.ndarray) -> dict:
    """Lead statistics of flat predicted / expert leads (rad)."""
    p, e = pred.ravel(), label.ravel()
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    corr = float(np.corrcoef(p, e)[0, 1]) if p.std() > 0 and e.std() > 0 else 0.0
    slope = float((p * e).sum() / (e * e).sum()) if (e * e).sum() > 0 else 0.0
    return {"lead_expert_rms": rms(e), "lead_policy_rms": rms(p), "err_rms": rms(p - e), "slope": slope, "corr": corr}


def summarize_task(episodes: list[dict]) -> dict:
    """Chunk fit per k (completed episodes) and the mean gains (all probed frames)."""
    leads_p, leads_e, grip = {}, {}, []
    for ep in (e for e in episodes if e["success"]):
        n = len(ep["labels"])
        for t, chunk in ep["preds"].items():
            horizon = len(chunk)
            if t + horizon > n:
                continue
            lead_p = chunk[:, :NUM_JOINTS] - ep["q"][t]  # (H, 7)
            lead_e = ep["labels"][t : t + horizon, :NUM_JOINTS] - ep["q"][t]  # (H, 7)
            for k in (k for k in CHUNK_INDICES if k < horizon):
                leads_p.setdefault(k, []).append(lead_p[k])
                leads_e.setdefault(k, []).append(lead_e[k])
            grip.append(chunk[0, NUM_JOINTS] - ep["labels"][t, NUM_JOINTS])
    chunk_fit = {str(k): _fit(np.array(leads_p[k]), np.array(leads_e[k])) for k in sorted(leads_p)}
    gains = [g for ep in episodes for g in ep["gains"]]
    out = {
        "episodes": len(episodes),
        "completed": sum(e["success"] for e in episodes),
        "chunk_frames": len(grip),
        "chunk_fit": chunk_fit,
        "gripper_err_rms": float(np.sqrt(np.mean(np.square(grip)))) if grip else None,
        "gain_frames": len(gains),
    }
    object_jac = np.array([g for ep in episodes for g in ep.get("object_gains", [])])  # (F, 7, 2)
    out["object_gain"] = {
        "frames": len(object_jac),
        # RMS over frames of the Jacobian's Frobenius norm: rad of the last target per m of object motion
        "norm_rms": float(np.sqrt(np.mean(np.sum(object_jac**2, axis=(1, 2))))) if len(object_jac) else None,
        "mean": np.round(object_jac.mean(0), 4).tolist() if len(object_jac) else None,
    }
    for i, kind in enumerate(("sim", "state")):
        jac = np.array([g[i] for g in gains])  # (F, 7, 7)
        diag = np.diagonal(jac, axis1=1, axis2=2)  # (F, 7)
        off = jac[:, ~np.eye(NUM_JOINTS, dtype=bool)]
        out[f"gain_{kind}"] = {
            "diag": [round(float(x), 4) for x in diag.mean(0)],
            "diag_mean": float(diag.mean()),
            "offdiag_abs_mean": float(np.abs(off).mean()),
        }
    return out


def build_for_task(
    policy: str, ckpt: str, task: str, device: str = "cpu", noise_scale: float = 1.0, randomization: str = ""
):
    """(env, policy) for one task, as eval.py builds them (the policy's cameras, resolution and training env,
    unless `randomization` names another)."""
    from tau.sim.evaluate import EvalConfig, build_policy, make_env, resolve

    ecfg = resolve(
        EvalConfig(
            policy=policy,
            ckpt=ckpt,
            tasks=task,
            workers=0,
            videos=0,
            device=device,
            noise_scale=noise_scale,
            randomization=randomization,
        )
    )
    built = build_policy(ecfg)
    return make_env(ecfg, built, task), built


def run(cfg: ProbeConfig, command: str | None = None) -> dict:
    from tau.sim.evaluate import _atomic_write, provenance

    t0, prov = time.time(), provenance(command)
    per_task = {}
    for task in parse_tasks(cfg.tasks):
        env, policy = build_for_task(cfg.policy, cfg.ckpt, task, cfg.device, cfg.noise_scale, cfg.randomization)
        episodes = [probe_episode(env, policy, cfg.seed + i, cfg) for i in range(cfg.episodes)]
        env.close()
        per_task[task] = summarize_task(episodes)
        print_task(cfg.name, task, per_task[task])
    result = {"name": cfg.name, "config": asdict(cfg), "per_task": per_task}
    result["provenance"] = {**prov, "wall_s": round(time.time() - t0, 1)}
    path = Path(cfg.out) / cfg.name / "probe.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    _atomic_write(path, json.dumps(result, indent=1) + "\n")
    print(f"wrote {path}")
    return result


def print_task(name: str, task: str, rec: dict) -> None:
    fit = rec["chunk_fit"]
    cells = ", ".join(
        f"k={k}: err {v['err_rms']:.3f} / lead {v['lead_expert_rms']:.3f} slope {v['slope']:.2f}"
        for k, v in fit.items()
    )
    print(
        f"{name} {task}: {rec['completed']}/{rec['episodes']} expert episodes completed; {cells}; "
        f"gain sim {rec['gain_sim']['diag_mean']:.2f} state {rec['gain_state']['diag_mean']:.2f}; "
        f"object gain {_object_cell(rec)} rad/m",
        flush=True,
    )


def _object_cell(rec: dict) -> str:
    gain = rec.get("object_gain") or {}  # probes written before the object gain have none
    return "—" if gain.get("norm_rms") is None else f"{gain['norm_rms']:.2f}"


def table(out: str | Path) -> str:
    """<out>/probe.md from <out>/*/probe.json (one row per probe and task); returns the markdown."""
    from tau.sim.report import read_results, write_table

    results = read_results(out, "probe.json", "python -m tau.sim.probe ckpt=...")
    ks = [str(k) for k in CHUNK_INDICES]
    head = [
        "probe",
        "task",
        "expert done",
        *[f"err / lead k={k}" for k in ks],
        "gripper err",
        "gain sim",
        "gain state",
        "object gain",
    ]
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in results:
        for task, rec in r["per_task"].items():
            fit = rec["chunk_fit"]
            cells = [f"{fit[k]['err_rms']:.3f} / {fit[k]['lead_expert_rms']:.3f}" if k in fit else "—" for k in ks]
            grip = "—" if rec["gripper_err_rms"] is None else f"{rec['gripper_err_rms']:.4f}"
            gains = [f"{rec[g]['diag_mean']:.2f}" for g in ("gain_sim", "gain_state")]
            md.append(
                "| "
                + " | ".join(
                    [
                        r["name"],
                        task,
                        f"{rec['completed']} / {rec['episodes']}",
                        *cells,
                        grip,
                        *gains,
                        _object_cell(rec),
                    ]
                )
                + " |"
            )
    return write_table(Path(out) / "probe.md", md, results)


def main(argv: list[str] | None = None) -> dict | None:
    from tau.sim.report import diagnostic_main

    return diagnostic_main(
        argv, "tau.sim.probe", ProbeConfig, ProbeTableConfig, run, table, lambda cfg: cfg.policy in ("ckpt", "bc")
    )


if __name__ == "__main__":
    main()
