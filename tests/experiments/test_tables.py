"""The study tables and their statistics, on hand-made eval results (no training, no simulator)."""

import json
import math

import pytest

from tau.experiments.runner import RunConfig, ensure_base, eval_command, train_command, training_done
from tau.experiments.stats import average_rate, combine, wilson_interval
from tau.experiments.studies import GENERALIZATION, LADDER, STUDIES, TABLE1, TABLE2, Study
from tau.experiments.tables import build_table, markdown, stage_counts, table_csv, write_tables


def test_wilson_interval_matches_the_closed_form():
    # k = 0 of 20: the upper bound is z^2 / (n + z^2) exactly
    z = 1.959963984540054
    lo, hi = wilson_interval(0, 20)
    assert lo == 0.0 and hi == pytest.approx(z * z / (20 + z * z))
    # k = 10 of 20: symmetric about 0.5; Agresti & Coull's (1998) worked value for 10/20 is (0.299, 0.701)
    lo, hi = wilson_interval(10, 20)
    assert lo == pytest.approx(1 - hi) and (round(lo, 3), round(hi, 3)) == (0.299, 0.701)
    with pytest.raises(ValueError, match="successes=3, trials=2"):
        wilson_interval(3, 2)


def test_rates_pool_trials_and_spread_over_seeds():
    rate = combine([(10, 20), (14, 20), (18, 20)])
    assert rate.per_seed == (50.0, 70.0, 90.0)
    assert rate.mean == pytest.approx(70.0) and rate.std == pytest.approx(20.0)  # sample std (ddof = 1)
    assert (rate.successes, rate.trials) == (42, 60)
    lo, hi = rate.interval
    assert lo < 70.0 < hi and lo == pytest.approx(100 * wilson_interval(42, 60)[0])
    assert combine([(3, 20)]).std == 0.0
    avg = average_rate([combine([(20, 20), (0, 20)]), combine([(10, 20), (10, 20)])])
    assert avg.per_seed == (75.0, 25.0) and (avg.successes, avg.trials) == (40, 80)
    with pytest.raises(ValueError, match="different seed counts"):
        average_rate([combine([(1, 2)]), combine([(1, 2), (1, 2)])])


def _trials(task: str, stages: list[tuple[bool, bool, bool]], variant_index=None) -> list[dict]:
    return [
        {
            "task": task,
            "trial": i,
            "stages": list(s),
            "success": s[2],
            "failure": "" if s[2] else "timeout",
            "variant_index": (i % 2) if variant_index is None else variant_index,
        }
        for i, s in enumerate(stages)
    ]


def _result(study: Study, per_task: dict[str, list[tuple[bool, bool, bool]]], variant="nominal") -> dict:
    trials = [t for task in study.tasks for t in _trials(task, per_task[task])]
    return {"name": "x", "config": {"variant": variant}, "trials": trials, "provenance": {"git_commit": "abc"}}


def _write(root, study, row, seed, variant, result):
    path = root / "runs" / row / f"seed{seed}" / f"eval_{variant}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result))


ALL = (True, True, True)
GRASP = (True, False, False)
NONE = (False, False, False)


def test_table2_counts_stages_per_seed_and_averages_final_stages(tmp_path):
    # τ: seed 0 succeeds in 2 of 4 plug trials, seed 1 in 4 of 4; every other task all or nothing
    plug = {0: [ALL, ALL, GRASP, NONE], 1: [ALL] * 4}
    for seed in (0, 1):
        per_task = {
            "plug_insertion": plug[seed],
            "usb_insertion": [GRASP] * 4,
            "stamp_press": [ALL] * 4,
            "whiteboard_erasing": [NONE] * 4,
        }
        _write(tmp_path, TABLE2, "tau_wrist", seed, "nominal", _result(TABLE2, per_task))
    per_task = {t: [GRASP] * 4 for t in TABLE2.tasks}
    _write(tmp_path, TABLE2, "no_tactile", 0, "nominal", _result(TABLE2, per_task))
    _write(tmp_path, TABLE2, "no_tactile", 1, "nominal", _result(TABLE2, per_task))
    table = build_table(tmp_path, TABLE2)
    assert [r["name"] for r in table["rows"]] == ["tau_wrist", "no_tactile"]
    tau = table["rows"][0]["variants"]["nominal"]["all"]
    plug_final = tau["tasks"]["plug_insertion"][2]
    assert plug_final["per_seed"] == [50.0, 100.0] and plug_final["successes"] == 6 and plug_final["trials"] == 8
    assert tau["tasks"]["plug_insertion"][0]["mean"] == 87.5  # Grasp: 3/4 and 4/4
    assert tau["avg"]["per_seed"] == [37.5, 50.0]  # (50 + 0 + 100 + 0) / 4, (100 + 0 + 100 + 0) / 4
    assert tau["avg"]["std"] == pytest.approx(math.sqrt(((37.5 - 43.75) ** 2 + (50 - 43.75) ** 2) / 1), abs=0.01)
    md = markdown(table, TABLE2)
    assert "| τ (Ours) | 88 / 75 / 75 | 100 / 0 / 0 | 100 / 100 / 100 | 0 / 0 / 0 | 43.75 ± 8.84 |" in md
    assert "w/o Tactile Module (= π0.5) | 100 / 0 / 0" in md
    # τ's 7 of 16 final stages against 0 of 16: the intervals separate, and the order is the paper's
    assert "Ordering by Avg. — paper: τ (Ours) > w/o Tactile Module (= π0.5); ours: τ (Ours) > w/o" in md
    assert "(the paper's where resolved;" in md
    csv_text = table_csv(table)
    assert "tau_wrist,τ (Ours),nominal,all,plug_insertion,Insertion,75.0,35.36,6,8" in csv_text
    assert "Seeds" not in md and "mean over 2 seed(s) × 4 trials" in md

    # a row recorded at fewer seeds than another: the table says how many each row has
    (tmp_path / "runs" / "no_tactile" / "seed1" / "eval_nominal.json").unlink()
    md = markdown(build_table(tmp_path, TABLE2), TABLE2)
    assert "mean over each row's seeds (1-2, column Seeds) × 4 trials per task" in md
    assert "| τ (Ours) | 2 | 88 / 75 / 75 |" in md and "| w/o Tactile Module (= π0.5) | 1 | 100 / 0 / 0 |" in md


def test_generalization_splits_the_two_object_and_distractor_sets(tmp_path):
    usb = [ALL, NONE, ALL, ALL]  # set 1 (even trials): 2 of 2; set 2 (odd trials): 1 of 2
    per_task = {"usb_insertion": usb, "whiteboard_erasing": [ALL] * 4}
    _write(tmp_path, GENERALIZATION, "tau_wrist", 0, "unseen_objects", _result(GENERALIZATION, per_task))
    _write(tmp_path, GENERALIZATION, "tau_wrist", 0, "nominal", _result(GENERALIZATION, per_task))
    table = write_tables(tmp_path, GENERALIZATION)
    sets = table["rows"][0]["variants"]["unseen_objects"]
    assert sets["set1"]["tasks"]["usb_insertion"][2]["mean"] == 100.0
    assert sets["set2"]["tasks"]["usb_insertion"][2]["mean"] == 50.0
    assert sets["all"]["tasks"]["usb_insertion"][2]["mean"] == 75.0
    md = (tmp_path / "table.md").read_text()
    assert "**unseen objects**" in md and "| USB Insertion | unseen objects | 25, 35 | 100, 50 |" in md
    assert (tmp_path / "stages.png").stat().st_size > 1000


def test_stage_counts_name_a_missing_task():
    with pytest.raises(ValueError, match="no trial of task stamp_press"):
        stage_counts({"name": "m", "trials": _trials("plug_insertion", [ALL])}, "stamp_press")


def test_commands_are_hydra_multiruns_with_fixed_directories(tmp_path):
    cfg = RunConfig(scale="cpu", runs=str(tmp_path))
    row = TABLE2.rows[0]
    cmd = train_command(cfg, TABLE2, row, [0, 2], base="/b/last")
    assert cmd[1:3] == ["train.py", "-m"] and "experiment=sim_recipe" in cmd and "backbone.init=/b/last" in cmd
    assert "seed=0,2" in cmd and "ckpt_path=null" in cmd and "hydra.sweep.subdir=seed${seed}" in cmd
    assert "ckpt_path=last" in train_command(cfg, TABLE2, row, [1], base=None, resume=True)
    runs = [tmp_path / "a" / "seed0", tmp_path / "a" / "seed1"]
    ev = eval_command(cfg, GENERALIZATION, row, runs, "distractors")
    assert f"ckpt={runs[0]},{runs[1]}" in ev and "trials=40" in ev and "out=${ckpt}/eval/distractors" in ev
    assert "tasks=[usb_insertion,whiteboard_erasing]" in ev
    assert "trials=20" in eval_command(cfg, GENERALIZATION, row, runs, "nominal")
    assert not any(o.startswith("randomization=") for o in ev)  # the env of the policy's training data


def test_a_row_trained_under_wide_placement_is_scored_under_moderate(tmp_path):
    (row,) = [r for r in LADDER.rows if r.name == "pi05_dart_lr3e-3_wide"]
    cfg = RunConfig(scale="cpu", runs=str(tmp_path))
    assert "data.generator.randomization=wide" in train_command(cfg, LADDER, row, [0], base=None)
    ev = eval_command(cfg, LADDER, row, [tmp_path / "seed0"], "nominal")
    assert ev.index("randomization=moderate") > ev.index("workers=2")  # after the scale's own eval overrides


def test_the_pi0_row_has_pi0_s_backbone_and_its_own_base(tmp_path):
    (row,) = [r for r in TABLE1.rows if r.name == "pi0"]
    assert row.base == "pi0_base" and {r.base for r in TABLE1.rows if r is not row} == {"pi05_base"}
    cmd = train_command(RunConfig(scale="cpu"), TABLE1, row, [0], base=ensure_base(RunConfig(base_pi0="/p0"), row.base))
    assert "backbone.arch=pi0" in cmd and "backbone.state_encoding=suffix" in cmd and "backbone.init=/p0" in cmd
    assert ensure_base(RunConfig(base="none"), "pi0_base") is None  # base=none: every row from scratch
    default = ensure_base(RunConfig(runs=str(tmp_path), dry_run=True), "pi0_base")  # dry run: prints the base's job
    assert default.endswith("base/cpu/pi0_base/seed0/checkpoints/last")
    with pytest.raises(ValueError, match="base_pi0=DIR"):  # a π0.5 base given for every row does not fit π0
        ensure_base(RunConfig(base="/p05"), "pi0_base")


def test_a_run_is_done_only_at_its_max_steps(tmp_path):
    run = tmp_path / "seed0"
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "config.yaml").write_text("trainer:\n  max_steps: 100\n")
    assert not training_done(run)
    last = run / "checkpoints" / "last"
    last.mkdir(parents=True)
    (last / "config.json").write_text(json.dumps({"provenance": {"step": 50}}))
    assert not training_done(run)  # killed at step 50
    (last / "config.json").write_text(json.dumps({"provenance": {"step": 100}}))
    assert training_done(run)


def test_every_study_row_names_a_paper_row_or_a_lever():
    for study in STUDIES.values():
        names = [r.name for r in study.rows]
        assert len(set(names)) == len(names), study.name
        assert set(study.paper) <= set(names), study.name


def test_train_wall_is_read_from_provenance_or_unknown_when_file_times_are_out_of_order(tmp_path):
    """A run directory copied without its times must not report a 0 s (or negative) training."""
    import os

    from tau.experiments.tables import train_wall

    (tmp_path / ".hydra").mkdir()
    (tmp_path / "checkpoints" / "last").mkdir(parents=True)
    start, last = tmp_path / ".hydra" / "config.yaml", tmp_path / "checkpoints" / "last" / "config.json"
    start.write_text("{}")
    last.write_text("{}")
    os.utime(start, (1000.0, 1000.0))
    os.utime(last, (1900.5, 1900.5))
    assert train_wall(tmp_path, {})["wall_s"] == 900.5
    os.utime(last, (1000.0, 1000.0))  # what a plain `cp -r` of both files within a second gives
    wall = train_wall(tmp_path, {})
    assert wall["wall_s"] is None and wall["wall_s_source"].startswith("unknown")
    # a checkpoint that records its fit start and its save time is read, whatever the file times say
    prov = {"time": "2026-12-15T19:56:53+00:00", "saved_at": "2026-12-15T20:12:10.500+00:00"}
    assert train_wall(tmp_path, prov)["wall_s"] == 917.5


def test_an_ordering_the_trials_cannot_resolve_is_printed_as_such(tmp_path):
    """1 of 4 against 0 of 4 final stages: the 95 % intervals overlap, so no order is claimed."""
    for row, plug in (("tau_wrist", [ALL, NONE, NONE, NONE]), ("no_tactile", [NONE] * 4)):
        per_task = {t: [NONE] * 4 for t in TABLE2.tasks} | {"plug_insertion": plug}
        _write(tmp_path, TABLE2, row, 0, "nominal", _result(TABLE2, per_task))
    md = markdown(build_table(tmp_path, TABLE2), TABLE2)
    assert "ours: τ (Ours) ≈ w/o Tactile Module (= π0.5) (no pair resolved;" in md


def test_a_resolved_pair_against_the_paper_s_order_is_named(tmp_path):
    """π0.5 completing 16 of 16 against τ's 0 of 16: separated intervals, opposite to the paper."""
    for row, trials in (("tau_wrist", [NONE] * 4), ("no_tactile", [ALL] * 4)):
        _write(tmp_path, TABLE2, row, 0, "nominal", _result(TABLE2, dict.fromkeys(TABLE2.tasks, trials)))
    md = markdown(build_table(tmp_path, TABLE2), TABLE2)
    assert "ours: w/o Tactile Module (= π0.5) > τ (Ours) (differs from the paper's;" in md


def _record(results, study, row, seed, overrides):
    """A seed as a committed study records it: train.json and its evaluations, no run directory."""
    dest = results / study.name / "runs" / row.name / f"seed{seed}"
    dest.mkdir(parents=True)
    (dest / "train.json").write_text(json.dumps({"overrides": [*overrides, f"seed={seed}", "ckpt_path=null"]}))
    for variant in study.variants:
        (dest / f"eval_{variant}.json").write_text("{}")


def test_seeds_recorded_in_the_results_are_kept_and_only_new_seeds_run(tmp_path, capsys):
    from tau.experiments.runner import run_study, train_overrides

    (row,) = [r for r in TABLE1.rows if r.name == "pi05"]
    results = tmp_path / "results"
    cfg = RunConfig(seeds=3, rows="pi05", base="none", runs=str(tmp_path / "runs"), results=str(results), dry_run=True)
    _record(results, TABLE1, row, 0, train_overrides(cfg, TABLE1, row, None))
    manifest = run_study(TABLE1, cfg)
    out = capsys.readouterr().out
    assert manifest["recorded_seeds"] == {"pi05": [0]} and "seed(s) [0] recorded" in out
    (train,) = [line for line in out.splitlines() if "python train.py" in line]
    assert "seed=1,2" in train and "backbone.init" not in train
    (evals,) = [line for line in out.splitlines() if "python eval.py" in line]
    assert "seed0" not in evals and "seed1" in evals and "seed2" in evals

    # a run directory that exists wins over the record: seed 0 is trained here again
    (tmp_path / "runs" / "table1" / "cpu" / "pi05" / "seed0").mkdir(parents=True)
    assert run_study(TABLE1, cfg)["recorded_seeds"] == {}
    assert "seed=0,1,2" in capsys.readouterr().out

    # a record trained otherwise (here: from a base) is refused, not mixed into this invocation's table
    other = tmp_path / "other"
    _record(other, TABLE1, row, 0, train_overrides(cfg, TABLE1, row, "/elsewhere/base/last"))
    with pytest.raises(ValueError, match=r"seed0/train.json records seed 0 of table1/pi05.*results=DIR"):
        run_study(TABLE1, RunConfig(**{**cfg.__dict__, "results": str(other), "runs": str(tmp_path / "r2")}))


def test_a_record_whose_numbers_hydra_respelled_is_kept_and_another_value_refused(tmp_path):
    """A multirun job records `optim.lr=3e-3` as `optim.lr=0.003`: the same number, so the seed is kept."""
    from tau.experiments.runner import run_study, train_overrides

    (row,) = [r for r in LADDER.rows if r.name == "pi05_dart_b32_lr3e-3_cnn_object_tokens_aux10"]
    cfg = RunConfig(seeds=1, rows=row.name, runs=str(tmp_path / "runs"), dry_run=True)
    respelled = [o.replace("optim.lr=3e-3", "optim.lr=0.003") for o in train_overrides(cfg, LADDER, row, None)]
    assert respelled != train_overrides(cfg, LADDER, row, None)
    _record(tmp_path / "same", LADDER, row, 0, respelled)
    same = RunConfig(**{**cfg.__dict__, "results": str(tmp_path / "same")})
    assert run_study(LADDER, same)["recorded_seeds"] == {row.name: [0]}
    _record(tmp_path / "other", LADDER, row, 0, [o.replace("optim.lr=0.003", "optim.lr=0.001") for o in respelled])
    with pytest.raises(ValueError, match=r"records seed 0 of ladder/"):
        run_study(LADDER, RunConfig(**{**cfg.__dict__, "results": str(tmp_path / "other")}))


def test_overrides_compare_as_hydra_parses_them():
    from tau.experiments.runner import _comparable

    assert _comparable(["a.b=true", "x=[p, q]", "lr=3e-3"]) == _comparable(["a.b=True", "x=[p,q]", "lr=0.003"])
    assert _comparable(["lr=3e-3"]) != _comparable(["lr=3e-4"]) and _comparable(["m=cnn"]) != _comparable(["m=vit"])


def test_a_study_recorded_at_every_seed_trains_no_base(tmp_path, capsys):
    from tau.experiments.runner import run_study, train_overrides

    (row,) = [r for r in TABLE2.rows if r.name == "no_ssl"]
    results = tmp_path / "results"
    cfg = RunConfig(seeds=2, rows="no_ssl", runs=str(tmp_path / "runs"), results=str(results), dry_run=True)
    for seed in (0, 1):
        _record(results, TABLE2, row, seed, train_overrides(cfg, TABLE2, row, "/the/base/of/another/clone"))
    assert run_study(TABLE2, cfg)["recorded_seeds"] == {"no_ssl": [0, 1]}
    assert "python " not in capsys.readouterr().out  # neither the base nor the row is trained or evaluated
