"""Reading τ runs back for analysis (used by notebooks/analyze_runs.ipynb).

A run directory holds `.hydra/config.yaml` (the composed config), `checkpoints/config.yaml` (the
resolved one, written by `callbacks.SaveRunArtifacts`) and `csv/metrics.csv` (Lightning's CSV
logger). A multirun directory holds one such directory per job. `variant_table` builds a table
shaped like the paper's Table 2: one row per variant, the last value of each chosen metric.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pandas as pd
import yaml

DEFAULT_COLUMNS = ("val/action_mse", "val/action_mse_mean_predictor", "val/il", "val/ssl", "train/loss")
ABLATION_LABELS = {"full": "τ", "no_action_seq": "w/o Action Seq.", "no_ssl": "w/o SSL"}
VIEW_LABELS = {"wrist": "Wrist", "front": "Front", "dual": "DualView"}


@dataclass
class Run:
    path: Path
    config: dict
    metrics: pd.DataFrame

    @property
    def variant(self) -> str:
        """'τ-Wrist', 'τ-Front w/o SSL', 'π0.5 (w/o Tactile Module)', ... from the run's model config."""
        cfg = self.config
        model = cfg.get("model", {})
        target = str(model.get("_target_", ""))
        if target.startswith("tau.models.pi05"):
            return "π0.5 (w/o Tactile Module)"
        if target and not target.startswith("tau.model."):
            return target.rsplit(".", 1)[-1]
        ablation = model.get("ablation", "full")
        view = VIEW_LABELS.get((model.get("ssl") or cfg.get("ssl") or {}).get("view"), "?")
        return f"τ-{view}" if ablation == "full" else f"τ-{view} {ABLATION_LABELS[ablation]}"

    def last(self, column: str) -> float:
        if column not in self.metrics:
            return float("nan")
        values = self.metrics[column].dropna()
        return float(values.iloc[-1]) if len(values) else float("nan")

    def curve(self, column: str) -> pd.Series:
        if column not in self.metrics:
            return pd.Series(dtype=float)
        frame = self.metrics[["step", column]].dropna()
        # A resumed run appends to metrics.csv: steps the interrupted run logged past its checkpoint repeat; keep the last.
        return frame.drop_duplicates("step", keep="last").set_index("step")[column]


def _read_config(run_dir: Path) -> dict:
    for candidate in (run_dir / "checkpoints" / "config.yaml", run_dir / ".hydra" / "config.yaml"):
        if candidate.exists():
            return yaml.safe_load(candidate.read_text()) or {}
    raise FileNotFoundError(f"{run_dir}: no checkpoints/config.yaml or .hydra/config.yaml")


def load_run(run_dir: str | Path) -> Run:
    run_dir = Path(run_dir)
    metrics_file = run_dir / "csv" / "metrics.csv"
    if not metrics_file.exists():
        raise FileNotFoundError(f"{run_dir}: no csv/metrics.csv (was the run logged with logger=csv?)")
    return Run(run_dir, _read_config(run_dir), pd.read_csv(metrics_file))


def find_runs(path: str | Path) -> list[Run]:
    """A run directory, or every run below a multirun directory (sorted by path)."""
    path = Path(path)
    if (path / "csv" / "metrics.csv").exists():
        return [load_run(path)]
    runs = [load_run(p.parent.parent) for p in sorted(path.glob("**/csv/metrics.csv"))]
    if not runs:
        raise FileNotFoundError(f"{path}: no run directories (csv/metrics.csv) below it")
    return runs


def variant_table(runs: list[Run], columns: tuple[str, ...] = DEFAULT_COLUMNS) -> pd.DataFrame:
    """Rows = variants (as in the paper's Table 2), columns = the last logged value of each metric."""
    rows = [{"variant": r.variant, **{c: r.last(c) for c in columns}, "run": r.path.name} for r in runs]
    return pd.DataFrame(rows).set_index("variant")


def ssl_columns(runs: list[Run]) -> list[str]:
    cols = {c for r in runs for c in r.metrics.columns if c.startswith("ssl/")}
    return sorted(cols)


def constant_columns(runs: list[Run], columns: list[str], rtol: float = 1e-9) -> list[str]:
    """Columns whose logged values never change in any run (e.g. c̄, a data statistic): not worth a panel."""
    out = []
    for c in columns:
        values = pd.concat([r.curve(c) for r in runs]) if runs else pd.Series(dtype=float)
        if len(values) and (values.max() - values.min()) <= rtol * max(1.0, abs(values.max())):
            out.append(c)
    return out


def smooth(series: pd.Series, span: int = 20) -> pd.Series:
    """An exponential moving average over the logged points (span in points), for curves noisy step to step."""
    return series.ewm(span=span, adjust=False).mean()


def plot_curves(ax, runs: list[Run], column: str, span: int = 20) -> None:
    """One line per run: the smoothed curve, with the raw values faint behind it."""
    for r in runs:
        raw = r.curve(column)
        if raw.empty:
            continue
        (line,) = ax.plot(raw.index, smooth(raw, span).values, label=r.variant, lw=1.5)
        ax.plot(raw.index, raw.values, color=line.get_color(), alpha=0.2, lw=0.8)
    ax.set_title(column, fontsize=9)
    ax.set_xlabel("step")


# ------------------------------------------------------------------------------------ closed loop
STAGE_LABELS = {
    "plug_insertion": ("Plug", ("Grasp", "Align", "Insertion")),
    "usb_insertion": ("USB", ("Grasp", "Align", "Insertion")),
    "stamp_press": ("Stamp", ("Pick", "Contact", "Stamp")),
    "whiteboard_erasing": ("Eraser", ("Pick", "Contact", "Wipe")),
}


def plot_stage_bars(table: dict, variant: str | None = None):
    """Stage-wise success per row (a study's table.json, tau.experiments.tables): one panel per task
    (per variant when the study has several), bars = mean over seeds, whiskers = 95 % Wilson interval
    of the pooled trials, dots = the seeds."""
    import matplotlib.pyplot as plt
    import numpy as np

    rows = table["rows"]
    variants = [variant] if variant else sorted({v for r in rows for v in r["variants"]}, key=_variant_order)
    tasks = table["tasks"]
    fig, axes = plt.subplots(
        len(variants), len(tasks), figsize=(3.2 * len(tasks), 2.6 * len(variants)), squeeze=False, sharey=True
    )
    width = 0.8 / max(1, len(rows))
    for i, var in enumerate(variants):
        for j, task in enumerate(tasks):
            ax = axes[i][j]
            name, stages = STAGE_LABELS.get(task, (task, ("1", "2", "3")))
            for k, r in enumerate(rows):
                if var not in r["variants"]:
                    continue
                cells = r["variants"][var]["all"]["tasks"][task]
                x = np.arange(3) + (k - (len(rows) - 1) / 2) * width
                means = [c["mean"] for c in cells]
                lo = [c["mean"] - c["wilson95"][0] for c in cells]
                hi = [c["wilson95"][1] - c["mean"] for c in cells]
                ax.bar(x, means, width, yerr=[lo, hi], capsize=2, label=r["label"], alpha=0.85)
                for s in range(3):
                    seeds = cells[s]["per_seed"]
                    if len(seeds) > 1:
                        ax.scatter([x[s]] * len(seeds), seeds, s=6, color="k", zorder=3)
            ax.set_xticks(range(3), stages, fontsize=8)
            ax.set_ylim(0, 105)
            ax.set_title(name + ("" if len(variants) == 1 else f" — {var}"), fontsize=9)
            if j == 0:
                ax.set_ylabel("success (%)")
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.06 * ((len(rows) + 1) // 2) / len(variants)))
    fig.legend(handles, labels, fontsize=7, loc="upper center", ncol=min(2, len(rows)), frameon=False)  # above the bars
    return fig


def _variant_order(v: str) -> int:
    return {"nominal": 0, "unseen_objects": 1, "distractors": 2}.get(v, 3)


def load_table(path: str | Path) -> dict:
    """A study's table.json (a results/sim/<study>/ directory or the file)."""
    import json

    path = Path(path)
    return json.loads((path / "table.json" if path.is_dir() else path).read_text())


def ssl_weights(checkpoint: str | Path, offsets=(3, 6, 9), max_episodes: int = 40, dataset_root=None) -> pd.DataFrame:
    """The SSL weights w of Eq. 8 over a run's training data's (t, t + Δk) pairs, as training computed them.

    checkpoint: an inference checkpoint (`<run>/checkpoints/last`) or a run directory. Its config.json
    gives the processor (the maps the model sees: normalized and pad-resized to Rt), c̄ (`stats`
    "cbar_per_offset", pooled over `offsets` as `ssl.cbar_mode=pooled`) and the data set
    (`dataset.root`, unless `dataset_root` is given). w is `tau.ssl.ssl_weights` with SSLConfig's
    clip and δ. Pairs past an episode's end are left out (training gives them w = 0).
    Returns a DataFrame with columns offset, w, task (one row per pair; the first `max_episodes` episodes).
    """
    import json

    import numpy as np
    import torch

    from datamodules.format import TACTILE_KEYS, LeRobotDataset
    from tau.processor import Processor
    from tau.ssl import SSLConfig
    from tau.ssl import ssl_weights as weights

    checkpoint = Path(checkpoint)
    if not (checkpoint / "config.json").is_file():
        checkpoint = checkpoint / "checkpoints" / "last"
    config = json.loads((checkpoint / "config.json").read_text())
    if not config.get("processor"):
        raise ValueError(f"{checkpoint}/config.json has no processor: a checkpoint older than the shared processor")
    processor = Processor.from_dict(config["processor"])
    per = (config.get("stats") or {}).get("cbar_per_offset")
    if not per or any(per[d - 1] is None for d in offsets):
        raise ValueError(f"{checkpoint}/config.json stats: no c̄ for offsets {list(offsets)} (a model without touch)")
    cbar = torch.tensor(float(np.mean([per[d - 1] for d in offsets])))
    reader = LeRobotDataset(Path(dataset_root or config["dataset"]["root"]))
    cfg = SSLConfig()
    rows = []
    for ep in range(min(max_episodes, reader.num_episodes)):
        arrays = reader.episode_frames(ep, list(TACTILE_KEYS))
        maps = processor.tactile(np.stack([arrays[k] for k in TACTILE_KEYS], 1).astype(np.float32))  # (T, S, C, Rt, Rt)
        task = reader.episodes[ep].task
        for d in offsets:
            if len(maps) <= d:
                continue
            now, later = maps[:-d], maps[d:]  # (T - d, S, C, Rt, Rt)
            pad = torch.zeros(len(now), 1, dtype=torch.bool)
            w, _ = weights(now, later[:, None], pad, cbar, cfg.w_min, cfg.w_max, cfg.delta)  # (T - d, 1)
            rows += [{"offset": d, "w": float(x), "task": task} for x in w[:, 0]]
    return pd.DataFrame(rows)


def success_by_step(results_dir: str | Path) -> pd.DataFrame:
    """Full-task success (mean over tasks, %) per row, seed and training step, from a study's result files:
    runs/<row>/seed<k>/eval_nominal_step<N>.json (earlier checkpoints) and eval_nominal.json at the run's
    final step (train.json). Empty when no earlier checkpoint was evaluated."""
    import json
    import re

    results_dir = Path(results_dir)
    rows = []
    for seed_dir in sorted(results_dir.glob("runs/*/seed*")):
        steps = {
            int(m.group(1)): f
            for f in seed_dir.glob("eval_nominal_step*.json")
            if (m := re.search(r"step(\d+)", f.name))
        }
        final = seed_dir / "eval_nominal.json"
        train = seed_dir / "train.json"
        if not steps:
            continue
        if final.is_file() and train.is_file():
            steps[json.loads(train.read_text())["step"]] = final
        for step, f in sorted(steps.items()):
            result = json.loads(f.read_text())
            finals = [v["rates"][2] for v in result["per_task"].values()]
            rows.append(
                {
                    "row": seed_dir.parent.name,
                    "seed": seed_dir.name,
                    "step": step,
                    "avg_final": sum(finals) / len(finals),
                }
            )
    return pd.DataFrame(rows, columns=["row", "seed", "step", "avg_final"])
