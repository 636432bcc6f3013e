"""Ladder rung 3b: a plain MLP regressor on the privileged object state (behaviour cloning, BC),
trained to convergence. An analysis tool, never a policy to deploy.

    python -m tau.sim.bc run [dart_std=0.01 episodes=100 steps=20000 name=bc_dart out=results/sim/ladder]

Rung 3 (`model=privileged`) gives π0.5's action head the object state; at the CPU recipe it sees each
frame less than once (3,000 steps at batch 8 over ~36k frames). This rung removes the head and the
training budget from the question: a 3 x 512 MLP maps [state, privileged vector, task one-hot] to the
whole chunk (H x 8, absolute joint targets, mean-squared error) and is trained for `steps` steps at
batch 256 (20,000 steps = ~130 passes over the data, ~3 min here alone). What it still loses against the
expert is what the demonstrations lose: states the policy reaches but the expert never visited.
`dart_std` collects the demonstrations with DART execution noise (`ExpertConfig.dart_std`): the env
executes the expert's targets plus a correlated perturbation, the labels are the expert's own targets,
so the data shows how to return to the path.

`run` collects privileged-only demonstrations (no cameras: the vector does not depend on them, seeds
0, 1, ... per task, failed episodes skipped, as `collect`), trains, writes the weights to
`outputs/bc/<name>/` (model.safetensors + bc.json: the config, the normalization, the task list; read
back weights-only) and evaluates them through `eval.py policy=bc ckpt=outputs/bc/<name>` on the
held-out seeds, writing `<out>/<name>/results.json` beside the other rungs (`python -m tau.sim.ladder
table` lists it). The numbers are ours (ours: the sizes, the optimizer and the step count).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from tau.sim.bc_policy import BC_FILE, WEIGHTS_FILE, BCPolicy, features, make_mlp
from tau.sim.registry import parse_tasks


@dataclass(frozen=True)
class BCConfig:
    """Args:
    tasks: "all" or a comma list; episodes: successful demonstrations per task (seeds 0, 1, ...).
    dart_std, dart_rho: the collection's DART execution noise (ExpertConfig; 0 = none).
    randomization, camera_preset: the collection and evaluation env (the recipe's: moderate, close).
    steps, batch, lr: AdamW with a one-cycle schedule (5 % warm-up), weight decay 1e-4; hidden, depth:
        the MLP; horizon: chunk length H (the recipe's 10).
    trials, replan_steps, workers: the evaluation (held-out seeds 100000 + i), `eval.py`'s meanings.
    name: the rung's name; ckpt_dir: where the weights go (outputs/bc/<name>); out: the results' root.
    """

    tasks: str = "all"
    episodes: int = 100
    dart_std: float = 0.0
    dart_rho: float = 0.9
    randomization: str = "moderate"
    camera_preset: str = "close"
    steps: int = 20_000
    batch: int = 256
    lr: float = 1e-3
    hidden: int = 512
    depth: int = 3
    horizon: int = 10
    seed: int = 0
    trials: int = 20
    replan_steps: int = 5
    workers: int = 2
    max_steps: int = 0
    name: str = "bc"
    ckpt_dir: str = ""
    out: str = "results/sim/ladder"

    def __post_init__(self) -> None:
        counts = dict(episodes=self.episodes, steps=self.steps, batch=self.batch, hidden=self.hidden)
        counts.update(depth=self.depth, horizon=self.horizon, trials=self.trials)
        if min(counts.values()) < 1 or self.lr <= 0 or self.dart_std < 0 or not 0 <= self.dart_rho < 1:
            raise ValueError(
                f"BCConfig: {counts} must be >= 1, lr={self.lr} > 0, dart_std={self.dart_std} >= 0, "
                f"dart_rho={self.dart_rho} in [0, 1)"
            )
        parse_tasks(self.tasks)  # unknown tasks fail here

    @property
    def weights_dir(self) -> Path:
        return Path(self.ckpt_dir or f"outputs/bc/{self.name}")

    @property
    def results_dir(self) -> Path:
        return Path(self.out) / self.name


# ------------------------------------------------------------------------------------- data
def _collect_task(args: tuple) -> dict:
    """One task's demonstrations (privileged only): {state (N, 8), privileged (N, P), action (N, 8), episode (N,)}."""
    from tau.sim.gl import use_headless_gl

    use_headless_gl()
    from tau.sim.collect import failure_budget, rollout
    from tau.sim.env import EnvConfig, TacAuraEnv
    from tau.sim.experts import ExpertConfig

    task, cfg = args
    env = TacAuraEnv(EnvConfig(task=task, cameras=(), randomization=cfg.randomization, camera_preset=cfg.camera_preset))
    expert_cfg = ExpertConfig(noise=True, dart_std=cfg.dart_std, dart_rho=cfg.dart_rho)
    out = {k: [] for k in ("state", "privileged", "action", "episode")}
    kept, seed, failed = 0, 0, []
    while kept < cfg.episodes:
        frames, info = rollout(env, seed, expert_cfg)
        seed += 1
        if not info["success"]:
            failed.append(seed - 1)
            if len(failed) > failure_budget(cfg.episodes, cfg.dart_std):  # collect's rule
                raise RuntimeError(
                    f"{task}: the expert failed on seeds {failed} before {cfg.episodes} episodes succeeded "
                    f"({kept} did; dart_std={cfg.dart_std})"
                )
            continue
        if frames and frames[0]["privileged"] is None:
            raise ValueError(f"task {task}: its privileged() names no target frame; rung 3b needs the object state")
        for f in frames:
            out["state"].append(f["obs"]["state"])
            out["privileged"].append(f["privileged"])
            out["action"].append(f["action"])
            out["episode"].append(kept)
        kept += 1
    env.close()
    return {k: np.asarray(v) for k, v in out.items()} | {"seeds_tried": seed}


def collect_privileged(cfg: BCConfig) -> dict:
    """Every task's demonstrations, concatenated; adds `task` (N,) indices into cfg's task list."""
    tasks = parse_tasks(cfg.tasks)
    jobs = [(t, cfg) for t in tasks]
    if cfg.workers > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=cfg.workers, mp_context=mp.get_context("spawn")) as pool:
            parts = list(pool.map(_collect_task, jobs))
    else:
        parts = [_collect_task(j) for j in jobs]
    data = {k: np.concatenate([p[k] for p in parts]) for k in ("state", "privileged", "action")}
    data["episode"] = np.concatenate([p["episode"] + 100_000 * i for i, p in enumerate(parts)])
    data["task"] = np.concatenate([np.full(len(p["episode"]), i) for i, p in enumerate(parts)])
    data["seeds_tried"] = {t: p["seeds_tried"] for t, p in zip(tasks, parts)}
    return data


def chunk_targets(action: np.ndarray, episode: np.ndarray, horizon: int) -> np.ndarray:
    """(N, A) per-frame actions -> (N, H, A) chunks from each frame, padded with the episode's last action."""
    n = len(action)
    idx = np.arange(n)[:, None] + np.arange(horizon)[None]  # (N, H)
    last = np.zeros(n, dtype=np.int64)
    ends = np.r_[np.flatnonzero(np.diff(episode) != 0), n - 1]  # last frame of each (contiguous) episode
    starts = np.r_[0, ends[:-1] + 1]
    for s, e in zip(starts, ends):
        last[s : e + 1] = e
    return action[np.minimum(idx, last[:, None])]


# ------------------------------------------------------------------------------------- model
def train(cfg: BCConfig, data: dict):
    """The MLP on normalized inputs and chunks; returns (net, normalization dict, final loss)."""
    import torch

    torch.manual_seed(cfg.seed)
    n_tasks = len(parse_tasks(cfg.tasks))
    x = features(data["state"], data["privileged"], data["task"], n_tasks)  # (N, D)
    y = chunk_targets(data["action"].astype(np.float32), data["episode"], cfg.horizon).reshape(len(x), -1)  # (N, H*8)
    norm = {"x_mean": x.mean(0), "x_std": x.std(0) + 1e-6, "y_mean": y.mean(0), "y_std": y.std(0) + 1e-6}
    xn = torch.from_numpy((x - norm["x_mean"]) / norm["x_std"])
    yn = torch.from_numpy((y - norm["y_mean"]) / norm["y_std"])
    net = make_mlp(x.shape[1], y.shape[1], cfg.hidden, cfg.depth)
    opt = torch.optim.AdamW(net.parameters(), cfg.lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.OneCycleLR(opt, cfg.lr, total_steps=cfg.steps, pct_start=0.05)
    gen = torch.Generator().manual_seed(cfg.seed)
    loss = torch.tensor(math.nan)
    for step in range(cfg.steps):
        b = torch.randint(0, len(xn), (cfg.batch,), generator=gen)
        loss = ((net(xn[b]) - yn[b]) ** 2).mean()
        if not torch.isfinite(loss):
            raise FloatingPointError(f"tau.sim.bc: loss {float(loss)} at step {step}")
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        if step % 5000 == 0:
            print(f"bc step {step}: loss {loss.item():.5f}", flush=True)
    return net.eval(), norm, loss.item()


def save(cfg: BCConfig, net, norm: dict, meta: dict) -> Path:
    """weights_dir/model.safetensors + bc.json (written to a temp name, then renamed)."""
    from safetensors.torch import save_file

    from datamodules.format.io import write_json

    d = cfg.weights_dir
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / f".{WEIGHTS_FILE}.tmp"
    save_file({k: v.detach().contiguous() for k, v in net.state_dict().items()}, str(tmp))
    tmp.replace(d / WEIGHTS_FILE)
    record = {"config": asdict(cfg), "tasks": list(parse_tasks(cfg.tasks)), **{k: v.tolist() for k, v in norm.items()}}
    write_json(d / BC_FILE, {**record, **meta})
    return d


# ------------------------------------------------------------------------------------- run
def run(cfg: BCConfig, command: str) -> dict:
    """Collect, train, save, evaluate; returns eval's result (also written to <out>/<name>/)."""
    from tau.sim.evaluate import EvalConfig, evaluate, print_table, write_results

    t0 = time.time()
    data = collect_privileged(cfg)
    t_collect = time.time() - t0
    net, norm, loss = train(cfg, data)
    t_train = time.time() - t0 - t_collect
    meta = {
        "frames": int(len(data["action"])),
        "seeds_tried": data["seeds_tried"],
        "final_loss": loss,
        "collect_s": round(t_collect, 1),
        "train_s": round(t_train, 1),
    }
    ckpt = save(cfg, net, norm, meta)
    ecfg = EvalConfig(
        policy="bc",
        ckpt=str(ckpt),
        tasks=cfg.tasks,
        trials=cfg.trials,
        replan_steps=cfg.replan_steps,
        workers=cfg.workers,
        videos=0,
        randomization=cfg.randomization,
        camera_preset=cfg.camera_preset,
        out=str(cfg.results_dir),
        name=cfg.name,
        max_steps=cfg.max_steps,
    )
    result = evaluate(ecfg, command=command)
    result["bc"] = {**meta, "config": asdict(cfg), "wall_s": round(time.time() - t0, 1)}
    write_results(result, ecfg.out)
    print_table(result)
    return result


def main(argv: list[str] | None = None) -> dict:
    from tau.sim.cli import parse_kv

    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] != "run":
        raise SystemExit("usage: python -m tau.sim.bc run [dart_std=0.01 episodes=100 steps=20000 name=NAME out=DIR]")
    cfg = parse_kv(BCConfig, argv[1:])
    return run(cfg, command=" ".join(["python -m tau.sim.bc", *argv]))


if __name__ == "__main__":
    main()


__all__ = ["BCConfig", "BCPolicy", "chunk_targets", "collect_privileged", "features", "run", "train"]
