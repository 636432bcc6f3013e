"""`python -m tau.experiments <command> [key=value ...]`

    python -m tau.experiments table2 seeds=3          # Table 2 (ablations of τ-Wrist) at the CPU scale
    python -m tau.experiments table1                  # Table 1 rows (π0, π0.5, the baselines, τ's views)
    python -m tau.experiments generalization          # unseen objects and distractors, USB and eraser
    python -m tau.experiments base                    # the multi-task π0.5 base only (the studies train it first)
    python -m tau.experiments base rows=pi0_base      # the π0 base (Table 1's π0 row fine-tunes from it)
    python -m tau.experiments table2 scale=gpu        # the same at the paper's scale (GPU configs)
    python -m tau.experiments table2 rows=tau_wrist,no_tactile dry_run=true   # print the commands
    python -m tau.experiments table table2            # rebuild results/sim/table2/table.* from its files
    python -m tau.experiments readme                  # README's results section from results/sim/*

Keys: tau.experiments.runner.RunConfig (seeds, scale, rows, runs, results, trials, base, base_pi0, dry_run).
A killed study continues where it stopped when the same command is run again; seeds recorded under
results/sim/<study>/runs/ whose run directories are not here (a fresh clone) are kept, not rerun, so
`table1 seeds=2 base=none` in a clone of the committed seed-0 record trains and evaluates seed 1 only.
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> None:
    from tau.experiments.runner import RunConfig, run_study
    from tau.experiments.studies import BASE, STUDIES
    from tau.sim.cli import parse_kv

    argv = sys.argv[1:] if argv is None else argv
    commands = (*STUDIES, "base", "table", "readme")
    if not argv or argv[0] not in commands:
        raise SystemExit(f"usage: python -m tau.experiments {{{'|'.join(commands)}}} [key=value ...]\n{__doc__}")
    command, rest = argv[0], argv[1:]
    if command == "readme":
        from tau.experiments.readme import update_readme

        print(update_readme(*rest))
        return
    if command == "table":
        from tau.experiments.tables import results_dir, write_tables

        if not rest or rest[0] not in STUDIES:
            raise SystemExit(f"usage: python -m tau.experiments table {{{'|'.join(STUDIES)}}} [scale=... results=...]")
        cfg = parse_kv(RunConfig, rest[1:])
        out = results_dir(cfg, STUDIES[rest[0]])
        write_tables(out, STUDIES[rest[0]])
        print((out / "table.md").read_text())
        return
    cfg = parse_kv(RunConfig, rest)
    study = BASE if command == "base" else STUDIES[command]
    if study is BASE:
        # the π0.5 base unless rows= names the π0 one (rows=pi0_base), which only the π0 row needs
        cfg = RunConfig(
            **{**cfg.__dict__, "seeds": 1, "base": "none", "base_pi0": "none", "rows": cfg.rows or "pi05_base"}
        )
    manifest = run_study(study, cfg)
    if not cfg.dry_run and study is not BASE:
        from tau.experiments.tables import results_dir

        print((results_dir(cfg, study) / "table.md").read_text())
    print(f"[experiments] {study.name}: {manifest['this_invocation_wall_s']} s")


if __name__ == "__main__":
    from tau.sim.gl import use_headless_gl

    use_headless_gl()
    main()
