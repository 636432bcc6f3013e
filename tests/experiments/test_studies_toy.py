"""The study commands at toy scale (slow tier): 2 seeds, 2 steps, 1 trial; they train, evaluate, write their
files, skip finished jobs when run again, and the notebook reads the results."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def _study(tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO), "XDG_CACHE_HOME": str(tmp_path / "cache"), "WANDB_MODE": "offline"}
    cmd = [
        sys.executable,
        "-m",
        "tau.experiments",
        *args,
        "scale=toy",
        f"runs={tmp_path / 'runs'}",
        f"results={tmp_path / 'results'}",
    ]
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=3000)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return proc


def test_table2_trains_evaluates_writes_and_resumes(tmp_path):
    proc = _study(tmp_path, "table2")
    out = tmp_path / "results" / "table2-toy"
    table = json.loads((out / "table.json").read_text())
    assert [r["name"] for r in table["rows"]] == ["tau_wrist", "no_action_seq", "no_ssl", "no_tactile"]
    for row in table["rows"]:
        assert row["variants"]["nominal"]["all"]["seeds"] == 2
    for name in ("table.md", "table.csv", "stages.png", "study.json"):
        assert (out / name).is_file(), name
    train = json.loads((out / "runs" / "tau_wrist" / "seed1" / "train.json").read_text())
    assert train["step"] == 2 and "backbone.init=" in train["command"] and train["wall_s"] > 0
    ev = json.loads((out / "runs" / "no_tactile" / "seed0" / "eval_nominal.json").read_text())
    assert "traces" not in ev["trials"][0] and ev["provenance"]["git_commit"]
    assert not list(out.rglob("*.safetensors")) and not list(out.rglob("*.ckpt"))  # never checkpoints
    assert "| τ (Ours) |" in proc.stdout
    # the base was trained first, once, on its own (multi-variant) data set
    base = tmp_path / "runs" / "base" / "toy" / "pi05_base" / "seed0" / "checkpoints" / "last" / "config.json"
    assert json.loads(base.read_text())["dataset"]["sim_env"]["variant"] == "nominal,distractors"

    # run again: every job is finished, nothing is trained or evaluated
    again = _study(tmp_path, "table2")
    assert "python train.py" not in again.stdout and "python eval.py" not in again.stdout
    history = json.loads((out / "study.json").read_text())
    assert len(history["invocations"]) == 2 and history["invocations"][1]["this_invocation_job_wall_s"] == {}
    assert history["invocations"][1]["recorded_seeds"] == {}  # run directories here: nothing taken from the record

    # a fresh clone of the results (no run directory): seeds=3 keeps the two recorded seeds, trains the third
    import shutil

    shutil.rmtree(tmp_path / "runs" / "table2" / "toy" / "no_tactile")
    more = _study(tmp_path, "table2", "seeds=3", "rows=no_tactile")
    assert "seed(s) [0, 1] recorded" in more.stdout and "seed=2 " in more.stdout
    rows = {r["name"]: r for r in json.loads((out / "table.json").read_text())["rows"]}
    assert rows["no_tactile"]["variants"]["nominal"]["all"]["seeds"] == 3
    assert rows["tau_wrist"]["variants"]["nominal"]["all"]["seeds"] == 2

    # the notebook reads the study's results and a run's SSL weights
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(REPO / "notebooks" / "analyze_runs.ipynb", as_version=4)
    os.environ["TAU_RUN_DIR"] = str(tmp_path / "runs" / "table2" / "toy")
    os.environ["TAU_RESULTS_DIR"] = str(out)
    try:
        NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(REPO)}}).execute()
    finally:
        del os.environ["TAU_RUN_DIR"], os.environ["TAU_RESULTS_DIR"]
    summary = nb.cells[-1].outputs[-1]["data"]["text/plain"]
    assert "closed_loop_rows" in summary and "τ (Ours)" in summary


def test_generalization_evaluates_both_object_sets(tmp_path):
    _study(tmp_path, "generalization", "base=none")
    table = json.loads((tmp_path / "results" / "generalization-toy" / "table.json").read_text())
    row = table["rows"][0]
    assert set(row["variants"]) == {"nominal", "unseen_objects", "distractors"}
    sets = row["variants"]["distractors"]
    assert sets["set1"]["tasks"]["usb_insertion"][0]["trials"] == 2  # 2 seeds x 1 trial per set
