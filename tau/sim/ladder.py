"""The learnability ladder's simulator rungs (issue 14): each rung is one `eval.py` command whose
results.json lands in results/sim/ladder/<rung>/, and a table is made from those files.

    python -m tau.sim.ladder run [rungs=expert,expert_blind,replay_k1,replay_k5,replay_k10 out=results/sim/ladder]
    python -m tau.sim.ladder table [out=results/sim/ladder]     # -> ladder.csv, ladder.md (from the files)

Rungs (all on the held-out seeds 100000..100019, 20 trials per task, noise on as in the data sets):
- expert: the privileged scripted experts (closed loop, touch and force feedback).
- expert_blind (rung 1): the same experts without touch: the insertion expert keeps the pre-slip
  in-hand pose, the press/wipe experts press to a fixed depth. A policy without touch is bounded by it.
- replay_k{1,5,10} (rung 2): the expert's recorded actions replayed open loop through the action
  interface, absolute joint targets, chunks of H = 10 re-planned every k steps: the interface's ceiling.
- bc_expert_data, bc_dart (rung 3b, `python -m tau.sim.bc run name=bc_expert_data` and `... dart_std=0.01
  name=bc_dart`): an MLP on the privileged object state trained to convergence, on the experts' data
  and on data collected with DART execution noise (tau/sim/bc.py); bc_dart_recipe_budget: the same with
  the CPU recipe's sample budget (3,000 steps at batch 8); listed here, run by their own command.
`run` executes the commands in this process one after another (each is what `python eval.py ...`
runs); `table` only reads the files, so committed results stay reproducible by their command.
"""

from __future__ import annotations

import csv
import io
import re
import sys
from dataclasses import dataclass
from pathlib import Path

COMMON = "tasks=all trials=20 workers=2 videos=0 expert_noise=true"
RUNGS: dict[str, str] = {
    "expert": "policy=expert",
    "expert_blind": "policy=expert_blind",
    "replay_k1": "policy=replay horizon=10 replan_steps=1 traces=false",
    "replay_k5": "policy=replay horizon=10 replan_steps=5 traces=false",
    "replay_k10": "policy=replay horizon=10 replan_steps=10 traces=false",
}

# Rung 3b (`python -m tau.sim.bc run ...`, its own command: it collects and trains before it evaluates);
# `table` lists its results.json beside the rungs above, in this order.
BC_RUNGS = ("bc_expert_data", "bc_dart", "bc_dart_recipe_budget")


@dataclass(frozen=True)
class LadderConfig:
    rungs: tuple[str, ...] = tuple(RUNGS)
    out: str = "results/sim/ladder"


def rung_args(rung: str, out: str) -> list[str]:
    if rung not in RUNGS:
        raise ValueError(f"unknown rung {rung!r}; expected one of {tuple(RUNGS)}")
    return [*f"{RUNGS[rung]} {COMMON}".split(), f"out={Path(out) / rung}", f"name={rung}"]


def run(cfg: LadderConfig) -> None:
    from tau.sim.cli import parse_kv
    from tau.sim.evaluate import EvalConfig, evaluate, print_table, provenance, write_results

    commit = provenance()["git_commit"]  # the code this process imported (workers re-import it)
    for rung in cfg.rungs:
        args = rung_args(rung, cfg.out)
        ecfg = parse_kv(EvalConfig, args)
        result = evaluate(ecfg, command=" ".join(["python eval.py", *args]))
        result["provenance"]["git_commit"] = commit
        write_results(result, ecfg.out)
        print_table(result)
        print(f"{rung}: {result['provenance']['wall_s']} s", flush=True)


def _natural(name: str) -> tuple:
    """Sort key that orders the numbers in a name by value (err2.5mm before err10mm)."""
    return tuple(
        (0, float(p), "") if re.fullmatch(r"\d+(\.\d+)?", p) else (1, 0.0, p)
        for p in re.split(r"(\d+(?:\.\d+)?)", name)
    )


def table(out: str | Path) -> str:
    """ladder.csv and ladder.md from results/sim/ladder/*/results.json; returns the markdown."""
    from tau.sim.evaluate import _atomic_write
    from tau.sim.report import read_results

    out = Path(out)
    results = read_results(out, "results.json", "python -m tau.sim.ladder run")
    order = {r: i for i, r in enumerate((*RUNGS, *BC_RUNGS))}
    results.sort(key=lambda r: (order.get(r["name"], len(order)), _natural(r["name"])))
    tasks = list(results[0]["per_task"])
    header = ["rung", *[results[0]["per_task"][t]["display"] for t in tasks], "avg", "wall_s", "command", "git_commit"]
    rows, md = [], []
    md.append("| " + " | ".join(header[:-2]) + " |")
    md.append("|" + "---|" * (len(header) - 2))
    for r in results:
        cells = []
        for t in tasks:
            v = r["per_task"][t]
            n = v["n"]
            cells.append(" / ".join(f"{round(rate * n / 100)}" for rate in v["rates"]) + f" of {n}")
        prov = r.get("provenance", {})
        wall = r["bc"]["wall_s"] if "bc" in r else prov.get("wall_s", "")  # rung 3b: collection + training + eval
        row = [r["name"], *cells, f"{r['avg']:.1f}", str(wall), prov.get("command", "")]
        rows.append([*row, prov.get("git_commit", "")])
        md.append("| " + " | ".join(row[:-1]) + " |")
    md.append("")
    md.append("Failure reasons (trials):")
    md.append("")
    md.append("| rung | " + " | ".join(results[0]["per_task"][t]["display"] for t in tasks) + " |")
    md.append("|" + "---|" * (len(tasks) + 1))
    for r in results:
        fails = [", ".join(f"{k} {n}" for k, n in r["per_task"][t].get("failures", {}).items()) or "—" for t in tasks]
        md.append(f"| {r['name']} | " + " | ".join(fails) + " |")
    buf = io.StringIO()
    csv.writer(buf).writerows([header, *rows])
    _atomic_write(out / "ladder.csv", buf.getvalue())
    text = "\n".join(md) + "\n"
    _atomic_write(out / "ladder.md", text)
    return text


def main(argv: list[str] | None = None) -> None:
    from tau.sim.cli import parse_kv
    from tau.sim.gl import use_headless_gl

    use_headless_gl()  # in-process rollouts render; before mujoco's first import

    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] not in ("run", "table"):
        raise SystemExit("usage: python -m tau.sim.ladder run|table [rungs=a,b out=DIR]")
    cfg = parse_kv(LadderConfig, argv[1:])
    for rung in cfg.rungs:
        rung_args(rung, cfg.out)  # unknown rungs fail before anything runs
    if argv[0] == "run":
        run(cfg)
    print(table(cfg.out))


if __name__ == "__main__":
    main()
