"""A study's result files, and its tables made from them (never from anything else).

`collect(study, cfg, manifest)` copies what each job produced into results/sim/<study>/ (small files
only: JSON, CSV, PNG; never checkpoints or videos):

    runs/<row>/seed<k>/train.json        command, commit, steps, wall time, final validation metrics
    runs/<row>/seed<k>/metrics.csv       the training curves (Lightning's CSV log)
    runs/<row>/seed<k>/eval_<variant>.json   eval.py's results.json without per-step traces
    study.json                           the manifest: every invocation's command, commit, machine, wall time
    table.json / table.csv / table.md    the study's table (paper layout) + statistics
    stages.png                           stage-wise success bars per row with 95 % intervals

`build_table(results_dir, study)` reads only those files, so `python -m tau.experiments table <study>`
rebuilds the tables of committed results anywhere.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import shutil
from datetime import datetime
from pathlib import Path

from tau.experiments.stats import average_rate, combine
from tau.experiments.studies import BASE, Study

DISPLAY = {
    "plug_insertion": ("Plug Insertion", ("Grasp", "Align", "Insertion")),
    "usb_insertion": ("USB Insertion", ("Grasp", "Align", "Insertion")),
    "stamp_press": ("Stamp Press", ("Pick", "Contact", "Stamp")),
    "whiteboard_erasing": ("Whiteboard Erasing", ("Pick", "Contact", "Wipe")),
}
VARIANT_LABELS = {"nominal": "in-distribution", "unseen_objects": "unseen objects", "distractors": "distractors"}


def results_dir(cfg, study: Study) -> Path:
    """results/sim/<study>/ at the cpu scale, results/sim/<study>-<scale>/ at the others."""
    name = study.name if cfg.scale == "cpu" else f"{study.name}-{cfg.scale}"
    return Path(cfg.results) / name


def _atomic_write(path: Path, text: str) -> None:
    from tau.sim.evaluate import _atomic_write as write

    path.parent.mkdir(parents=True, exist_ok=True)
    write(path, text)


# ------------------------------------------------------------------------------------ collect
def compact_eval(result: dict) -> dict:
    """eval.py's results.json without the per-step traces and the video paths (kept small for the repository)."""
    out = {k: v for k, v in result.items() if k != "trials"}
    out["trials"] = [{k: v for k, v in t.items() if k not in ("traces", "video")} for t in result["trials"]]
    return out


def train_wall(run: Path, prov: dict) -> dict:
    """{"wall_s", "wall_s_source"}: fit start to the last save. From the checkpoint's provenance ("time",
    "saved_at": they survive a copy of the run directory; a resumed run counts from its resume), else
    from the run's file times, where wall_s is None when they are not in order (a directory copied
    without -p) rather than a made-up 0."""
    if prov.get("time") and prov.get("saved_at"):
        wall = datetime.fromisoformat(prov["saved_at"]) - datetime.fromisoformat(prov["time"])
        return {
            "wall_s": round(wall.total_seconds(), 1),
            "wall_s_source": "checkpoint provenance: fit start to the last save",
        }
    started = (run / ".hydra" / "config.yaml").stat().st_mtime
    finished = (run / "checkpoints" / "last" / "config.json").stat().st_mtime
    source = "file times: .hydra/config.yaml (job start) to checkpoints/last/config.json (last save)"
    if finished <= started:
        return {"wall_s": None, "wall_s_source": f"unknown: {source} are not in order (copied without -p?)"}
    return {"wall_s": round(finished - started, 1), "wall_s_source": source}


def train_summary(run: Path) -> dict:
    """What reproduces and describes one training job, from its run directory."""
    import yaml

    last = json.loads((run / "checkpoints" / "last" / "config.json").read_text())
    prov = last.get("provenance") or {}
    overrides = yaml.safe_load((run / ".hydra" / "overrides.yaml").read_text()) or []
    metrics = {}
    metrics_file = run / "csv" / "metrics.csv"
    if metrics_file.is_file():
        import pandas as pd

        frame = pd.read_csv(metrics_file)
        for col in ("val/action_mse", "val/action_mse_mean_predictor", "val/il", "val/ssl", "train/loss"):
            if col in frame and frame[col].notna().any():
                metrics[col] = round(float(frame[col].dropna().iloc[-1]), 5)
    return {
        "command": "python train.py " + " ".join(overrides),
        "overrides": overrides,
        "git_commit": prov.get("commit"),
        "dirty": prov.get("dirty"),
        "step": prov.get("step"),
        "parameters": last.get("parameters"),
        **train_wall(run, prov),
        "final_metrics": metrics,
        "dataset": (last.get("dataset") or {}).get("root"),
    }


def collect(study: Study, cfg, manifest: dict) -> Path:
    """Copy the jobs' small outputs into the results directory, update study.json, rebuild the tables."""
    from tau.experiments.runner import eval_dir, eval_tag, seed_dir, study_evals, training_done
    from tau.sim.evaluate import provenance

    out = results_dir(cfg, study)
    for row in study.rows:
        for seed in manifest["seeds"]:
            run = seed_dir(cfg, study, row, seed)
            dest = out / "runs" / row.name / f"seed{seed}"
            if training_done(run):
                _atomic_write(dest / "train.json", json.dumps(train_summary(run), indent=1) + "\n")
                if (run / "csv" / "metrics.csv").is_file():
                    dest.mkdir(parents=True, exist_ok=True)
                    shutil.copyfile(run / "csv" / "metrics.csv", dest / "metrics.csv")
            for variant, step in study_evals(study, row):
                res = eval_dir(run, variant, step) / "results.json"
                if res.is_file():
                    compact = compact_eval(json.loads(res.read_text()))
                    _atomic_write(dest / f"eval_{eval_tag(variant, step)}.json", json.dumps(compact, indent=1) + "\n")
    history_file = out / "study.json"
    history = json.loads(history_file.read_text()) if history_file.is_file() else {"invocations": []}
    history.update(study=study.name, title=study.title, scale=cfg.scale)
    history["invocations"].append({**manifest, "provenance": provenance(manifest.get("command"))})
    _atomic_write(history_file, json.dumps(history, indent=1) + "\n")
    if study is not BASE:
        write_tables(out, study)
    return out


# ------------------------------------------------------------------------------------ tables
def stage_counts(result: dict, task: str, variant_index: int | None = None) -> tuple[list[int], int]:
    """(successes per stage, trials) of one task in one eval result (optionally one object/distractor set)."""
    trials = [t for t in result["trials"] if t["task"] == task]
    if variant_index is not None:
        trials = [t for t in trials if t.get("variant_index", 0) == variant_index]
    if not trials:
        raise ValueError(f"eval result {result.get('name')}: no trial of task {task} (variant_index {variant_index})")
    return [sum(bool(t["stages"][k]) for t in trials) for k in range(3)], len(trials)


def load_evals(out: Path, study: Study) -> dict:
    """{row: {variant: [result per seed, in seed order]}} from runs/<row>/seed*/eval_<variant>.json."""
    found = {}
    for row in study.rows:
        for variant in study.variants:
            files = sorted(
                (out / "runs" / row.name).glob(f"seed*/eval_{variant}.json"), key=lambda p: int(p.parent.name[4:])
            )
            if files:
                found.setdefault(row.name, {})[variant] = [json.loads(f.read_text()) for f in files]
    return found


def row_rates(results: list[dict], tasks: tuple[str, ...], variant_index: int | None = None) -> dict:
    """{task: [Rate per stage]} over the seeds' results, + "avg": the final-stage Rate averaged over tasks."""
    rates = {}
    for task in tasks:
        counts = [stage_counts(r, task, variant_index) for r in results]
        rates[task] = [combine([(c[0][k], c[1]) for c in counts]) for k in range(3)]
    rates["avg"] = average_rate([rates[t][2] for t in tasks])
    return rates


def build_table(out: Path, study: Study) -> dict:
    """The study's table as plain data (rows x variants x tasks x stages, with the statistics)."""
    evals = load_evals(out, study)
    table = {"study": study.name, "title": study.title, "tasks": list(study.tasks), "rows": []}
    for row in study.rows:
        if row.name not in evals:
            continue
        entry = {"name": row.name, "label": row.label, "variants": {}}
        for variant, results in evals[row.name].items():
            sets = [None] if variant == "nominal" else [None, 0, 1]
            entry["variants"][variant] = {}
            for vi in sets:
                rates = row_rates(results, study.tasks, vi)
                key = "all" if vi is None else f"set{vi + 1}"
                entry["variants"][variant][key] = {
                    "seeds": len(results),
                    "tasks": {t: [r.as_dict() for r in rates[t]] for t in study.tasks},
                    "avg": rates["avg"].as_dict(),
                }
            entry["variants"][variant]["provenance"] = [r.get("provenance", {}) for r in results]
        table["rows"].append(entry)
    table["paper"] = study.paper
    return table


def _cell(stages: list[dict]) -> str:
    return " / ".join(f"{s['mean']:.0f}" for s in stages)


def _final(stage: dict, seeds: int) -> str:
    lo, hi = stage["wilson95"]
    spread = f" ± {stage['std']:.1f}" if seeds > 1 else ""
    return f"{stage['mean']:.1f}{spread} [{lo:.0f}–{hi:.0f}]"


def markdown(table: dict, study: Study) -> str:
    tasks = table["tasks"]
    lines = []
    for variant in study.variants:
        rows = [r for r in table["rows"] if variant in r["variants"]]
        if not rows:
            continue
        seeds = rows[0]["variants"][variant]["all"]["seeds"]
        trials = rows[0]["variants"][variant]["all"]["tasks"][tasks[0]][0]["trials"] // max(seeds, 1)
        counts = sorted({r["variants"][variant]["all"]["seeds"] for r in rows})
        mixed = len(counts) > 1  # rows recorded at different numbers of seeds: each row says its own
        over = f"each row's seeds ({counts[0]}-{counts[-1]}, column Seeds)" if mixed else f"{seeds} seed(s)"
        head = f"**{VARIANT_LABELS[variant]}**, " if len(study.variants) > 1 else ""
        lines.append(f"{head}stage-wise success (%), mean over {over} × {trials} trials per task")
        lines.append("")
        lines.append(
            "| Model / Task | "
            + ("Seeds | " if mixed else "")
            + " | ".join(f"{DISPLAY[t][0]}<br>{' / '.join(DISPLAY[t][1])}" for t in tasks)
            + " | Avg. |"
        )
        lines.append("|---" * (len(tasks) + 2 + mixed) + "|")
        for r in rows:
            v = r["variants"][variant]["all"]
            avg = v["avg"]
            spread = f" ± {avg['std']:.2f}" if v["seeds"] > 1 else ""
            lines.append(
                f"| {r['label']} | "
                + (f"{v['seeds']} | " if mixed else "")
                + " | ".join(_cell(v["tasks"][t]) for t in tasks)
                + f" | {avg['mean']:.2f}{spread} |"
            )
        lines.append("")
        lines.append(
            "Final stage: mean ± std over seeds [95 % Wilson interval over the pooled trials]"
            + (" — and per object / distractor set" if variant != "nominal" else "")
        )
        lines.append("")
        sets = ["all"] if variant == "nominal" else ["all", "set1", "set2"]
        cols = [f"{DISPLAY[t][0]}" + ("" if s == "all" else f" ({s})") for t in tasks for s in sets]
        lines.append("| Model | " + " | ".join(cols) + " |")
        lines.append("|---" * (len(cols) + 1) + "|")
        for r in rows:
            vs = r["variants"][variant]
            cells = [_final(vs[s]["tasks"][t][2], vs[s]["seeds"]) for t in tasks for s in sets]
            lines.append(f"| {r['label']} | " + " | ".join(cells) + " |")
        lines.append("")
    paper = _paper_lines(table, study)
    if paper:
        lines += paper
    return "\n".join(lines) + "\n"


def _paper_lines(table: dict, study: Study) -> list[str]:
    """The paper's final-stage numbers beside ours, and whether the orderings agree."""
    if not study.paper or study.name == "generalization":
        return _generalization_paper_lines(table, study) if study.paper else []
    tasks = table["tasks"]
    measured = {r["name"]: r["variants"]["nominal"]["all"] for r in table["rows"] if "nominal" in r["variants"]}
    lines = ["Paper (real robot, final stage %) beside ours (TacAura-Sim, final stage %, mean over seeds):", ""]
    lines.append("| Model | " + " | ".join(DISPLAY[t][0] for t in tasks) + " | Avg. paper | Avg. ours |")
    lines.append("|---" * (len(tasks) + 3) + "|")
    labels = {r.name: r.label for r in study.rows}
    for name, numbers in study.paper.items():
        ours = measured.get(name)
        cells = [f"{p} / {ours['tasks'][t][2]['mean']:.0f}" if ours else f"{p} / —" for p, t in zip(numbers, tasks)]
        avg_ours = f"{ours['avg']['mean']:.2f}" if ours else "not run"
        lines.append(f"| {labels[name]} | " + " | ".join(cells) + f" | {sum(numbers) / 4:.2f} | {avg_ours} |")
    lines.append("")
    ran = [n for n in study.paper if n in measured]
    if len(ran) >= 2:
        paper_order = sorted(ran, key=lambda n: -sum(study.paper[n]))
        avg = {n: measured[n]["avg"] for n in ran}
        our_order = sorted(ran, key=lambda n: -avg[n]["mean"])
        chain = labels[our_order[0]]
        for a, b in itertools.pairwise(our_order):
            chain += (" ≈ " if _overlap(avg[a], avg[b]) else " > ") + labels[b]
        lines.append(
            "Ordering by Avg. — paper: " + " > ".join(labels[n] for n in paper_order) + f"; ours: {chain} "
            f"({_order_verdict(paper_order, avg)}; ≈: the pooled trials' 95 % intervals overlap)."
        )
        lines.append("")
    return lines


def _overlap(a: dict, b: dict) -> bool:
    """Two averages the trials cannot order: their pooled 95 % Wilson intervals overlap."""
    return a["wilson95"][0] <= b["wilson95"][1] and b["wilson95"][0] <= a["wilson95"][1]


def _order_verdict(paper_order: list[str], avg: dict) -> str:
    """How our resolved pairs (non-overlapping intervals) compare with the paper's ordering."""
    # combinations keep the paper's order: in each pair the paper ranks a above b
    resolved = [(a, b) for a, b in itertools.combinations(paper_order, 2) if not _overlap(avg[a], avg[b])]
    if not resolved:
        return "no pair resolved"
    against = any(avg[a]["mean"] < avg[b]["mean"] for a, b in resolved)
    return "differs from the paper's" if against else "the paper's where resolved"


def _generalization_paper_lines(table: dict, study: Study) -> list[str]:
    lines = ["Paper (real robot, τ-Wrist final stage %: in-distribution; set 1, set 2) beside ours:", ""]
    lines.append("| Task | setting | paper | ours (τ-Wrist) |")
    lines.append("|---|---|---|---|")
    ours = next((r for r in table["rows"] if r["name"] == "tau_wrist"), None)
    for task, by_variant in study.paper["tau_wrist"].items():
        for variant, numbers in by_variant.items():
            if ours is None or variant not in ours["variants"]:
                got = "not run"
            elif variant == "nominal":
                got = f"{ours['variants'][variant]['all']['tasks'][task][2]['mean']:.0f}"
            else:
                v = ours["variants"][variant]
                got = ", ".join(f"{v[s]['tasks'][task][2]['mean']:.0f}" for s in ("set1", "set2"))
            lines.append(f"| {DISPLAY[task][0]} | {VARIANT_LABELS[variant]} | {', '.join(map(str, numbers))} | {got} |")
    lines.append("")
    return lines


def table_csv(table: dict) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(
        [
            "row",
            "label",
            "variant",
            "set",
            "task",
            "stage",
            "mean",
            "std",
            "successes",
            "trials",
            "wilson_lo",
            "wilson_hi",
        ]
    )
    for r in table["rows"]:
        for variant, sets in r["variants"].items():
            for s, v in sets.items():
                if s == "provenance":
                    continue
                for task, stages in v["tasks"].items():
                    for k, st in enumerate(stages):
                        name = DISPLAY.get(task, (task, ("1", "2", "3")))[1][k]
                        w.writerow(
                            [
                                r["name"],
                                r["label"],
                                variant,
                                s,
                                task,
                                name,
                                st["mean"],
                                st["std"],
                                st["successes"],
                                st["trials"],
                                *st["wilson95"],
                            ]
                        )
                a = v["avg"]
                w.writerow(
                    [
                        r["name"],
                        r["label"],
                        variant,
                        s,
                        "avg",
                        "final",
                        a["mean"],
                        a["std"],
                        a["successes"],
                        a["trials"],
                        *a["wilson95"],
                    ]
                )
    return buf.getvalue()


def write_tables(out: Path, study: Study) -> dict:
    """table.json, table.csv, table.md and stages.png from the result files under `out`."""
    table = build_table(out, study)
    _atomic_write(out / "table.json", json.dumps(table, indent=1) + "\n")
    _atomic_write(out / "table.csv", table_csv(table))
    _atomic_write(out / "table.md", markdown(table, study))
    if table["rows"]:
        from tau.analysis import plot_stage_bars

        fig = plot_stage_bars(table)
        fig.savefig(out / "stages.png", dpi=110, bbox_inches="tight")
        import matplotlib.pyplot as plt

        plt.close(fig)
    return table
