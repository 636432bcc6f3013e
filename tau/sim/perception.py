"""Does a vision policy's encoder see where the object is? Linear read-outs of the object's position from the
image tokens a trained policy's action expert attends to, on held-out seeds. A ladder diagnostic (issue 14):
it separates "the encoder does not localize the object" from "it does, and the action head does not use it".

    python -m tau.sim.perception ckpt=PATH [tasks=all fit_episodes=20 episodes=10 every=2 name=NAME out=DIR]
    python -m tau.sim.perception table [out=DIR]   # -> <out>/perception.md from every <out>/*/perception.json

The scripted expert drives the env as collection does (DART `dart_std`), and at every `every`-th step the
policy's image tokens (`embed_image`: SigLIP + projector, per camera, flattened) and the privileged object
state (`tau.sim.collect.PRIVILEGED_LAYOUT`, recorded, never fed to the policy) are taken. A ridge read-out is
fitted on `fit_episodes` expert episodes (seeds `fit_seed` + i; ours: neither the collection's seeds, 0 +,
nor the evaluation's, 100000 +), its penalty chosen by leave-episodes-out cross-validation on those alone,
and scored on `episodes` held-out ones (seeds `seed` + i, eval.py's). Quantities (mm, RMS of the 3-D error):

- obj: the object's position in the workspace;
- obj_tcp: the object minus the gripper's TCP (what a grasp must null);
- target: the hole / paper / board region;
each over all frames and over the frames before the object is held (`pre`: the object rests where the
scene placed it, which the joint state reveals only through the expert's approach).

Read-outs compared: the fit set's mean (no input), the joint state, the trained encoder's tokens per camera
and all cameras together, and the same encoder at its initialization (`init_seed`: what training added).
A policy trained with `model.object_tokens` carries its own read-out (the object_aux head, fitted on its whole
training set); its prediction is scored as it stands (`head`), no fit.
Writes <out>/<name>/perception.json (config, provenance, per task); prints a line per task.
"""

from __future__ import annotations

import copy
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from tau.sim.registry import parse_tasks

# (name, PRIVILEGED_LAYOUT slice, mm per unit): positions in dm, the object-minus-TCP offset in cm
QUANTITIES = (("obj", "obj_pos_dm", 100.0), ("obj_tcp", "obj_minus_tcp_cm", 10.0), ("target", "target_pos_dm", 100.0))
HEAD = "head"  # the policy's own object_aux read-out (model.object_tokens), scored without a fit
ALPHAS = tuple(10.0**e for e in range(-6, 4))  # ridge penalties, relative to the mean squared feature norm (ours)


@dataclass(frozen=True)
class PerceptionConfig:
    """Args:
    ckpt: a τ / π0.5 vision checkpoint (a model with cameras). tasks: "all" or a comma list.
    fit_episodes, fit_seed: the expert episodes the read-outs are fitted on (seeds fit_seed + i).
    episodes, seed: the held-out episodes they are scored on (seeds seed + i; eval.py's).
    every: take a frame every this many control steps. dart_std: the expert's execution noise (collection's).
    folds: leave-episodes-out folds choosing the ridge penalty. init_seed: the seed of the untrained encoder.
    name, out: results go to <out>/<name>/perception.json.
    """

    ckpt: str = ""
    tasks: str = "all"
    fit_episodes: int = 20
    fit_seed: int = 300_000
    episodes: int = 10
    seed: int = 100_000
    every: int = 2
    dart_std: float = 0.01
    folds: int = 5
    init_seed: int = 0
    device: str = "cpu"
    name: str = "perception"
    out: str = "results/sim/ladder/perception"

    def __post_init__(self) -> None:
        if not self.ckpt:
            raise ValueError("perception: needs ckpt=PATH (a vision policy's checkpoint)")
        if self.episodes < 1 or self.every < 1 or self.dart_std < 0:
            raise ValueError(
                f"perception: episodes={self.episodes}, every={self.every} must be >= 1, dart_std={self.dart_std} >= 0"
            )
        if not 2 <= self.folds <= self.fit_episodes:
            raise ValueError(f"perception: folds={self.folds}; expected 2 <= folds <= fit_episodes={self.fit_episodes}")
        if self.fit_seed < self.seed + self.episodes and self.seed < self.fit_seed + self.fit_episodes:
            raise ValueError(
                f"perception: fit seeds {self.fit_seed}.. and held-out seeds {self.seed}.. overlap; the read-outs "
                "must be scored on episodes they were not fitted on"
            )
        parse_tasks(self.tasks)


@dataclass(frozen=True)
class PerceptionTableConfig:
    out: str = PerceptionConfig.out


# ------------------------------------------------------------------------------------- read-outs
def gram(x: np.ndarray) -> np.ndarray:
    """(N, D) features -> the (N, N) linear kernel, computed once per feature set (float32 products, float64 sum)."""
    x32 = np.asarray(x, np.float32)
    return (x32 @ x32.T).astype(np.float64)


def kernel_ridge(k: np.ndarray, fit: np.ndarray, test: np.ndarray, y: np.ndarray, alphas) -> list[np.ndarray]:
    """Ridge on features centred on the `fit` rows, from their kernel k (N, N) over every row.

    fit, test: row indices; y (len(fit), Q). Returns one (len(test), Q) prediction per alpha; each penalty is
    alpha x the mean squared centred feature norm of the fit rows. One eigendecomposition serves every alpha."""
    row_mean = k[:, fit].mean(1)  # (N,) <x_i, mean_fit>
    total = row_mean[fit].mean()  # |mean_fit|^2
    centred = k - row_mean[:, None] - row_mean[None, :] + total  # <x_i - m, x_j - m>
    k_ff, k_tf = centred[np.ix_(fit, fit)], centred[np.ix_(test, fit)]
    evals, evecs = np.linalg.eigh(k_ff)
    scale = max(float(np.trace(k_ff)) / len(fit), 1e-12)
    y_mean = y.mean(0)
    proj = evecs.T @ (y - y_mean)  # (F, Q)
    return [k_tf @ (evecs @ (proj / (np.maximum(evals, 0.0) + a * scale)[:, None])) + y_mean for a in alphas]


def ridge_fit_predict(x_fit: np.ndarray, y_fit: np.ndarray, x_test: np.ndarray, alpha: float) -> np.ndarray:
    """Ridge in dual form (features >> frames): x (N, D), y (N, Q) -> predictions (M, Q) for x_test (M, D)."""
    k = gram(np.concatenate([x_fit, x_test]))
    n = len(x_fit)
    return kernel_ridge(k, np.arange(n), np.arange(n, len(k)), y_fit, [alpha])[0]


def choose_alphas(k: np.ndarray, ys: dict[str, np.ndarray], groups: np.ndarray, folds: int) -> dict[str, float]:
    """Per target, the penalty of ALPHAS with the least leave-episodes-out squared error, from the fit rows'
    kernel k (N, N) and targets ys {name: (N, Q)} alone; one eigendecomposition per fold serves every target."""
    episodes = np.unique(groups)
    assignment = {e: i % folds for i, e in enumerate(episodes)}
    fold = np.array([assignment[g] for g in groups])
    names = list(ys)
    y = np.concatenate([ys[n] for n in names], axis=1)  # (N, sum Q)
    cols = np.cumsum([0] + [ys[n].shape[1] for n in names])
    errors = np.zeros((len(names), len(ALPHAS)))
    for f in range(folds):
        train, test = np.flatnonzero(fold != f), np.flatnonzero(fold == f)
        for i, pred in enumerate(kernel_ridge(k, train, test, y[train], ALPHAS)):
            sq = (pred - y[test]) ** 2
            errors[:, i] += [sq[:, cols[j] : cols[j + 1]].sum() for j in range(len(names))]
    return {n: ALPHAS[int(np.argmin(errors[j]))] for j, n in enumerate(names)}


def rms_mm(pred: np.ndarray, true: np.ndarray, mm: float) -> float:
    """RMS over frames of the 3-D error's norm, in mm."""
    return float(np.sqrt(((pred - true) ** 2).sum(1).mean()) * mm)


def score(fit: dict, test: dict, folds: int) -> dict:
    """Per feature set and quantity: the held-out error (mm) of its ridge read-out; `mean` = no input.

    fit / test: {"features": {set: (N, D)}, "targets": {quantity: (N, 3)}, "episode": (N,), "held": (N,) bool}.
    """
    out: dict = {"frames_fit": int(len(fit["episode"])), "frames_test": int(len(test["episode"]))}
    pre = ~test["held"]
    out["frames_test_pre"] = int(pre.sum())
    n_fit, n_test = len(fit["episode"]), len(test["episode"])
    fit_rows, test_rows = np.arange(n_fit), np.arange(n_fit, n_fit + n_test)
    kernels = {f: gram(np.concatenate([x, test["features"][f]])) for f, x in fit["features"].items()}
    alphas = {
        f: choose_alphas(k[np.ix_(fit_rows, fit_rows)], fit["targets"], fit["episode"], folds)
        for f, k in kernels.items()
    }
    results: dict = {}
    for qname, _, mm in QUANTITIES:
        y_fit, y_test = fit["targets"][qname], test["targets"][qname]
        mean = np.broadcast_to(y_fit.mean(0), y_test.shape)
        row = {"mean": _errors(mean, y_test, pre, mm)}
        for fname, k in kernels.items():
            alpha = alphas[fname][qname]
            pred = kernel_ridge(k, fit_rows, test_rows, y_fit, [alpha])[0]
            row[fname] = {**_errors(pred, y_test, pre, mm), "alpha": alpha}
        results[qname] = row
    for qname, _, mm in QUANTITIES:
        if qname in test.get(HEAD, {}):
            results[qname][HEAD] = _errors(test[HEAD][qname], test["targets"][qname], pre, mm)
    out["rmse_mm"] = results
    return out


def _errors(pred: np.ndarray, true: np.ndarray, pre: np.ndarray, mm: float) -> dict:
    return {"all": rms_mm(pred, true, mm), "pre": rms_mm(pred[pre], true[pre], mm) if pre.any() else None}


# ------------------------------------------------------------------------------------- frames
class Encoders:
    """The trained policy's image tokens per camera, and the same architecture at its initialization."""

    def __init__(self, wrapper, init_seed: int) -> None:
        import torch

        from tau.models.base import build_model
        from tau.models.pi05.model import target_columns

        self.policy = wrapper.policy  # tau.policy.TauPolicy
        model = self.policy.model
        if not self.policy.cameras or not hasattr(getattr(model, "backbone", None), "embed_image"):
            raise ValueError(
                f"perception: {type(model).__name__} reads no camera through a π0.5 backbone; it needs a vision policy"
            )
        spec = copy.deepcopy(self.policy.config["model"])
        if isinstance(spec.get("backbone"), dict):
            spec["backbone"]["init"] = None  # the architecture's own initialization, not a pretrained base
        torch.manual_seed(init_seed)
        self.init = build_model(spec, training=False).to(self.policy.device).eval()
        head = getattr(model, "object_aux_head", None)  # the quantities its own read-out predicts, and where
        columns = {q: target_columns(head.keys, key) for q, key, _ in QUANTITIES} if head is not None else {}
        self.head_columns = {q: c for q, c in columns.items() if c is not None}

    def __call__(self, obs: dict) -> dict[str, np.ndarray]:
        import torch

        batch = self.policy.batch(obs)
        feats = {}
        with torch.no_grad():
            for name, model in (("trained", self.policy.model), ("init", self.init)):
                per_cam = [
                    model.backbone.embed_image(batch["images"][c]).flatten().float().cpu().numpy()
                    for c in self.policy.cameras
                ]
                if name == "trained":
                    feats.update({f"trained_{c}": f for c, f in zip(self.policy.cameras, per_cam)})
                feats[f"{name}_all"] = np.concatenate(per_cam)
            head = getattr(self.policy.model, "object_aux_head", None)  # model.object_tokens: its own read-out
            if head is not None:
                tokens = torch.from_numpy(feats["trained_all"])[None].to(self.policy.device)  # (1, C * N * W)
                pred = head.to_recorded_units(head(tokens))[0].double().cpu().numpy()  # (T,)
                feats[HEAD] = {q: pred[c] for q, c in self.head_columns.items()}  # {quantity: (3,)}
        feats["state"] = np.asarray(obs["state"], np.float64)
        return feats


def _targets(env, slices: dict[str, slice]) -> tuple[dict[str, np.ndarray], bool]:
    from tau.sim.collect import privileged_vector

    vec = privileged_vector(env)
    return {q: np.asarray(vec[slices[key]], np.float64) for q, key, _ in QUANTITIES}, bool(env.privileged()["held"])


def expert_frames(env, encode, seeds: range, every: int, dart_std: float) -> dict:
    """Frames of expert episodes at `seeds`: features, targets, episode index and whether the object is held."""
    from tau.sim.collect import PRIVILEGED_SLICES
    from tau.sim.experts import ExpertConfig
    from tau.sim.registry import make_expert

    slices = PRIVILEGED_SLICES
    feats, targets, episode, held = [], [], [], []
    for seed in seeds:
        obs = env.reset(seed)
        expert = make_expert(env, ExpertConfig(dart_std=dart_std), seed)
        for t in range(env.max_steps):
            label = expert.act()
            if t % every == 0:
                feats.append(encode(obs))
                tgt, is_held = _targets(env, slices)
                targets.append(tgt)
                episode.append(seed)
                held.append(is_held)
            obs, info = env.step(expert.executed(label))
            if info["success"]:
                break
    out = {
        "features": {k: np.stack([f[k] for f in feats]) for k in feats[0] if k != HEAD},
        "targets": {k: np.stack([t[k] for t in targets]) for k in targets[0]},
        "episode": np.array(episode),
        "held": np.array(held),
    }
    if HEAD in feats[0]:  # a prediction per quantity (N, 3), not a feature to fit on
        out[HEAD] = {q: np.stack([f[HEAD][q] for f in feats]) for q in feats[0][HEAD]}
    return out


def run(cfg: PerceptionConfig, command: str | None = None) -> dict:
    from tau.sim.evaluate import _atomic_write, provenance
    from tau.sim.probe import build_for_task

    t0, prov = time.time(), provenance(command)
    per_task = {}
    for task in parse_tasks(cfg.tasks):
        env, wrapper = build_for_task("ckpt", cfg.ckpt, task, cfg.device)
        encode = Encoders(wrapper, cfg.init_seed)
        fit = expert_frames(env, encode, range(cfg.fit_seed, cfg.fit_seed + cfg.fit_episodes), cfg.every, cfg.dart_std)
        test = expert_frames(env, encode, range(cfg.seed, cfg.seed + cfg.episodes), cfg.every, cfg.dart_std)
        env.close()
        per_task[task] = score(fit, test, cfg.folds)
        print_task(cfg.name, task, per_task[task])
    result = {"name": cfg.name, "config": asdict(cfg), "per_task": per_task}
    result["provenance"] = {**prov, "wall_s": round(time.time() - t0, 1)}
    path = Path(cfg.out) / cfg.name / "perception.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    _atomic_write(path, json.dumps(result, indent=1) + "\n")
    print(f"wrote {path}")
    return result


# ------------------------------------------------------------------------------------- report
def _cell(rec: dict, fset: str, qname: str, part: str = "all") -> str:
    value = rec["rmse_mm"][qname].get(fset, {}).get(part)
    return "—" if value is None else f"{value:.1f}"


def _head_cell(rec: dict, qname: str, part: str = "all") -> str:
    """ " / own head X" when the checkpoint carries its object_aux read-out, else ""."""
    return f" / own head {_cell(rec, HEAD, qname, part)}" if HEAD in rec["rmse_mm"][qname] else ""


def _best_camera(rec: dict, qname: str, part: str) -> str:
    cams = {k: v[part] for k, v in rec["rmse_mm"][qname].items() if k.startswith("trained_") and k != "trained_all"}
    cams = {k: v for k, v in cams.items() if v is not None}
    if not cams:
        return "—"
    best = min(cams, key=cams.get)
    return f"{cams[best]:.1f} ({best.removeprefix('trained_')})"


def print_task(name: str, task: str, rec: dict) -> None:
    cells = ", ".join(
        f"{q}: mean {_cell(rec, 'mean', q)} / state {_cell(rec, 'state', q)} / init {_cell(rec, 'init_all', q)} / "
        f"trained {_cell(rec, 'trained_all', q)}{_head_cell(rec, q)} mm"
        for q, _, _ in QUANTITIES
    )
    print(f"{name} {task}: {rec['frames_fit']} fit / {rec['frames_test']} held-out frames; {cells}", flush=True)


def table(out: str | Path) -> str:
    """<out>/perception.md from <out>/*/perception.json (one row per checkpoint and task); returns the markdown."""
    from tau.sim.report import read_results, write_table

    results = read_results(out, "perception.json", "python -m tau.sim.perception ckpt=...")
    cols = [("obj", "pre"), ("obj_tcp", "pre"), ("target", "all")]
    head = ["checkpoint", "task", "frames fit / held-out"]
    for q, part in cols:
        label = q if part == "all" else f"{q} before the grasp"
        head += [f"{label}: mean / state / init / trained", f"{label}: best camera"]
    md = [
        "Held-out linear read-out error (mm, RMS of the 3-D error); mean = no input, state = the joint state, "
        "init = the encoder before training, trained = its tokens from every camera; own head = the policy's own "
        "object_aux read-out (model.object_tokens), scored without a fit.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for r in results:
        for task, rec in r["per_task"].items():
            cells = [r["name"], task, f"{rec['frames_fit']} / {rec['frames_test']}"]
            for q, part in cols:
                cells.append(
                    " / ".join(_cell(rec, f, q, part) for f in ("mean", "state", "init_all", "trained_all"))
                    + _head_cell(rec, q, part)
                )
                cells.append(_best_camera(rec, q, part))
            md.append("| " + " | ".join(cells) + " |")
    return write_table(Path(out) / "perception.md", md, results)


def main(argv: list[str] | None = None) -> dict | None:
    from tau.sim.report import diagnostic_main

    return diagnostic_main(
        argv, "tau.sim.perception", PerceptionConfig, PerceptionTableConfig, run, table, lambda cfg: True
    )


if __name__ == "__main__":
    main()
