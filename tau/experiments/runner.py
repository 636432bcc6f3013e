"""Running a study: Hydra multiruns of train.py and eval.py, resumable, then the result files.

For each row, the seeds whose training is not finished go into one multirun

    python train.py -m <scale overrides> <row overrides> [backbone.init=<the row's base>] seed=0,1,2 ckpt_path=null
        hydra.sweep.dir=<runs>/<study>/<scale>/<row> hydra.sweep.subdir=seed${seed}

and the finished checkpoints whose evaluation is missing into one per variant

    python eval.py -m ckpt=<row>/seed0,<row>/seed1 variant=V tasks=[...] trials=N <scale eval overrides>
        out=${ckpt}/eval/V hydra.sweep.dir=<row>/eval_V

Resumable at two levels: a finished job is skipped by its files (a training run whose
checkpoints/last/ is at trainer.max_steps; an evaluation's results.json), and a training job killed
midway resumes from its own checkpoints/last.ckpt (those seeds go into a multirun with
`ckpt_path=last` and their fixed run directories; seeds never started into one with `ckpt_path=null`).
A seed whose run directory is absent but whose train.json and evaluations are in the results directory
(a fresh clone of committed results) is kept as recorded, so `seeds=3` adds seeds 1 and 2 to a study
recorded at one (`recorded_seed`; it refuses a record trained with other overrides).
Run directories (checkpoints) live under `runs` (outputs/experiments/, not committed); the small
result files go to results/sim/<study>/ (`tau.experiments.tables.collect`).
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from tau.experiments.studies import BASE, SCALES, Row, Scale, Study

REPO = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class RunConfig:
    """Args:
    seeds: training seeds per row (0 .. seeds-1; 0 = the scale's default).
    scale: cpu | gpu | toy (tau.experiments.studies.SCALES).
    rows: a comma list of row names to run (empty = all the study's rows).
    runs: where run directories (checkpoints) go; results: where the study's result files go.
    trials: eval trials per task (0 = the scale's).
    base: the π0.5 base checkpoint every row but π0 fine-tunes from ("" = the base study's pi05_base,
        trained first when missing; "none" = train from scratch).
    base_pi0: the π0 base checkpoint the π0 row fine-tunes from (a π0.5 one does not fit its
        backbone): "" = follow `base` when it is "" (the base study's pi0_base) or "none"; a
        directory; "none". With `base=DIR` the π0 row needs `base_pi0=DIR|none`.
    dry_run: print the commands instead of running them.
    """

    seeds: int = 0
    scale: str = "cpu"
    rows: str = ""
    runs: str = "outputs/experiments"
    results: str = "results/sim"
    trials: int = 0
    base: str = ""
    base_pi0: str = ""
    dry_run: bool = False

    def __post_init__(self) -> None:
        if self.scale not in SCALES:
            raise ValueError(f"scale={self.scale!r}; expected one of {tuple(SCALES)}")
        if self.seeds < 0 or self.trials < 0:
            raise ValueError(f"seeds={self.seeds} and trials={self.trials} must be >= 0")

    @property
    def scale_config(self) -> Scale:
        return SCALES[self.scale]

    @property
    def n_seeds(self) -> int:
        return self.seeds or self.scale_config.seeds

    @property
    def n_trials(self) -> int:
        return self.trials or self.scale_config.trials


# ------------------------------------------------------------------------------------ job state
def row_dir(cfg: RunConfig, study: Study, row: Row) -> Path:
    return Path(cfg.runs) / study.name / cfg.scale / row.name


def seed_dir(cfg: RunConfig, study: Study, row: Row, seed: int) -> Path:
    return row_dir(cfg, study, row) / f"seed{seed}"


def training_done(run: Path) -> bool:
    """checkpoints/last/ exists and is at the run's trainer.max_steps (a killed run's last/ is earlier)."""
    last = run / "checkpoints" / "last" / "config.json"
    hydra_cfg = run / ".hydra" / "config.yaml"
    if not last.is_file() or not hydra_cfg.is_file():
        return False
    import yaml

    want = (yaml.safe_load(hydra_cfg.read_text()) or {}).get("trainer", {}).get("max_steps")
    step = (json.loads(last.read_text()).get("provenance") or {}).get("step")
    return isinstance(want, int) and isinstance(step, int) and step >= want


def eval_tag(variant: str, step: int | None = None) -> str:
    """An evaluation's name: <variant> (the last checkpoint) or <variant>_step<N> (checkpoint step_N)."""
    return variant if step is None else f"{variant}_step{step}"


def study_evals(study: Study, row: Row) -> list[tuple[str, int | None]]:
    """(variant, step) of every evaluation the study makes of one seed of `row`: each variant of the last
    checkpoint, then the nominal one at each of the row's eval_steps (a base is not evaluated by its study)."""
    variants = study.variants if study is not BASE else ()
    return [(v, None) for v in variants] + [("nominal", step) for step in row.eval_steps]


def eval_dir(run: Path, variant: str, step: int | None = None) -> Path:
    return run / "eval" / eval_tag(variant, step)


def eval_done(run: Path, variant: str, step: int | None = None) -> bool:
    return (eval_dir(run, variant, step) / "results.json").is_file()


def _comparable(overrides: list[str]) -> list[str]:
    """A training job's overrides without its seed and resume flag, with a base named only as present and
    each value as Hydra parses it (a multirun job's overrides.yaml re-renders `optim.lr=3e-3` as
    `optim.lr=0.003` and `true` as `True`)."""
    keep = [o for o in overrides if not o.startswith(("seed=", "ckpt_path="))]
    return sorted("backbone.init=<base>" if o.startswith("backbone.init=") else _canonical(o) for o in keep)


def _canonical(override: str) -> str:
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.errors import HydraException

    try:
        parsed = OverridesParser.create().parse_override(override)
    except HydraException:
        return override
    return f"{parsed.get_key_element()}={parsed.value()!r}"


def recorded_seed(cfg: RunConfig, study: Study, row: Row, seed: int) -> bool:
    """True when the study's results directory already holds this seed (train.json and every evaluation this
    study makes) and its run directory is not here (a fresh clone of committed results, or deleted
    checkpoints): the seed is then not trained or evaluated again. Raises when the record was trained
    with other overrides than this invocation would use (e.g. from a base, where this one is from scratch)."""
    from tau.experiments.tables import results_dir

    if study is BASE or seed_dir(cfg, study, row, seed).exists():  # a base's product is its checkpoint
        return False
    dest = results_dir(cfg, study) / "runs" / row.name / f"seed{seed}"
    evals = [dest / f"eval_{eval_tag(v, step)}.json" for v, step in study_evals(study, row)]
    if not (dest / "train.json").is_file() or not all(f.is_file() for f in evals):
        return False
    recorded = json.loads((dest / "train.json").read_text()).get("overrides")
    from_base = study.uses_base and base_choice(cfg, row.base) != "none"
    wanted = train_overrides(cfg, study, row, "<base>" if from_base else None)
    if not isinstance(recorded, list) or _comparable(recorded) != _comparable(wanted):
        raise ValueError(
            f"{dest}/train.json records seed {seed} of {study.name}/{row.name} trained with overrides "
            f"{recorded}, but this invocation trains with {wanted}: pass results=DIR to record this "
            "invocation apart, or seeds= / base= as the record was made"
        )
    return True


def row_available(row: Row) -> str:
    """'' when the row's model can be built here, else why not."""
    if not row.requires:
        return ""
    from tau.models.base import resolve_model_class

    try:
        resolve_model_class(row.requires)
    except ValueError as e:
        return f"model {row.requires} is not in this checkout ({str(e).splitlines()[0]})"
    conf = REPO / "conf" / "model" / f"{row.overrides[0].split('=', 1)[1]}.yaml"
    if not conf.is_file():
        return f"{conf.relative_to(REPO)} is missing"
    return ""


# ------------------------------------------------------------------------------------ commands
def train_overrides(cfg: RunConfig, study: Study, row: Row, base: str | None) -> list[str]:
    """The config of one row's training jobs: the scale's overrides, the row's, the base it starts from."""
    scale = cfg.scale_config
    overrides = list(scale.base if study is BASE else scale.train) + list(row.overrides)
    if base:
        overrides.append(f"backbone.init={base}")
    return overrides


def train_command(
    cfg: RunConfig, study: Study, row: Row, seeds: list[int], base: str | None, resume: bool = False
) -> list[str]:
    """resume: the seeds' own checkpoints/last.ckpt exist (ckpt_path=last continues each); else fresh runs."""
    return [
        sys.executable,
        "train.py",
        "-m",
        *train_overrides(cfg, study, row, base),
        "seed=" + ",".join(str(s) for s in seeds),
        f"ckpt_path={'last' if resume else 'null'}",
        f"hydra.sweep.dir={row_dir(cfg, study, row)}",
        "hydra.sweep.subdir=seed${seed}",
    ]


def eval_command(
    cfg: RunConfig, study: Study, row: Row, runs: list[Path], variant: str, step: int | None = None
) -> list[str]:
    """step: evaluate each run's checkpoints/step_<step>/ instead of its last checkpoint."""
    scale = cfg.scale_config
    ckpts = runs if step is None else [r / "checkpoints" / f"step_{step:06d}" for r in runs]
    tag = eval_tag(variant, step)
    out = "${ckpt}/eval/" + tag if step is None else "${ckpt}/../../eval/" + tag
    return [
        sys.executable,
        "eval.py",
        "-m",
        "ckpt=" + ",".join(str(c) for c in ckpts),
        f"variant={variant}",
        "tasks=[" + ",".join(study.tasks) + "]",
        f"trials={cfg.n_trials * (study.trials_factor if variant != 'nominal' else 1)}",
        *scale.eval,
        *row.eval_overrides,
        f"out={out}",
        f"hydra.sweep.dir={row_dir(cfg, study, row)}/eval_{tag}",
        "hydra.sweep.subdir=${hydra.job.num}",
    ]


def run_command(cmd: list[str], cfg: RunConfig, log: Path) -> float:
    """Run one Hydra multirun from the repository root; returns its wall time (s). Output is teed to `log`."""
    shown = shlex.join(["python", *cmd[1:]])
    print(f"[experiments] {shown}", flush=True)
    if cfg.dry_run:
        return 0.0
    env = {**os.environ, **cfg.scale_config.env}
    env.setdefault("PYTHONPATH", str(REPO))
    log.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    with log.open("a") as fh:
        fh.write(f"\n# {time.strftime('%Y-%m-%dT%H:%M:%S')} {shown}\n")
        fh.flush()
        proc = subprocess.run(cmd, cwd=REPO, env=env, stdout=fh, stderr=subprocess.STDOUT)
    if proc.returncode != 0:
        raise RuntimeError(f"command failed (exit {proc.returncode}); see {log}: {shown}")
    return time.time() - t0


# ------------------------------------------------------------------------------------ a study
def base_row(name: str = "pi05_base") -> Row:
    rows = {r.name: r for r in BASE.rows}
    if name not in rows:
        raise ValueError(f"base {name!r} is not a row of the base study ({sorted(rows)})")
    return rows[name]


def base_checkpoint(cfg: RunConfig, name: str = "pi05_base") -> Path:
    return seed_dir(cfg, BASE, base_row(name), 0)


def base_choice(cfg: RunConfig, name: str) -> str:
    """What RunConfig says about base `name`: "" (the base study's), "none" or a directory."""
    if name != "pi0_base":
        return cfg.base
    if cfg.base_pi0:
        return cfg.base_pi0
    if cfg.base not in ("", "none"):
        raise ValueError(
            f"base={cfg.base} is a π0.5 base, which the π0 row cannot start from (its backbone is π0's): "
            "give the π0 row its own with base_pi0=DIR, or base_pi0=none to train it from scratch"
        )
    return cfg.base


def ensure_base(cfg: RunConfig, name: str = "pi05_base") -> str | None:
    """Base `name`'s checkpoint directory to fine-tune from (trained now when missing), or None (from scratch)."""
    choice = base_choice(cfg, name)
    if choice == "none":
        return None
    if choice:
        return str(Path(choice).resolve())
    run = base_checkpoint(cfg, name)
    if not training_done(run):
        only = {"seeds": 1, "rows": name, "base": "none", "base_pi0": "none"}
        run_study(BASE, RunConfig(**{**cfg.__dict__, **only}))
    return str((run / "checkpoints" / "last").resolve())


def run_study(study: Study, cfg: RunConfig) -> dict:
    """Train and evaluate every pending job of the study, then write its result files; returns the manifest."""
    from tau.experiments.tables import collect

    t0 = time.time()
    wanted = [r for r in study.rows if not cfg.rows or r.name in cfg.rows.split(",")]
    unknown = set(cfg.rows.split(",")) - {r.name for r in study.rows} if cfg.rows else set()
    if unknown:
        raise ValueError(
            f"rows={cfg.rows}: {sorted(unknown)} are not rows of {study.name} ({[r.name for r in study.rows]})"
        )
    seeds = list(range(cfg.n_seeds))
    recorded = {r.name: [s for s in seeds if recorded_seed(cfg, study, r, s)] for r in wanted if not row_available(r)}
    # each base the rows still to run start from (π0.5's for all but π0), trained first when missing
    to_run = [r for r in wanted if r.name in recorded and len(recorded[r.name]) < len(seeds)]
    bases = {name: ensure_base(cfg, name) for name in dict.fromkeys(r.base for r in to_run)} if study.uses_base else {}
    skipped, wall = {}, {}
    log = Path(cfg.runs) / study.name / cfg.scale / "study.log"
    for row in wanted:
        why = row_available(row)
        if why:
            skipped[row.name] = why
            print(f"[experiments] {study.name}/{row.name}: not run ({why})", flush=True)
            continue
        base, kept = bases.get(row.base), recorded[row.name]
        if kept:
            print(
                f"[experiments] {study.name}/{row.name}: seed(s) {kept} recorded in the results, not run again",
                flush=True,
            )
        todo = [s for s in seeds if s not in kept]
        pending = [s for s in todo if not training_done(seed_dir(cfg, study, row, s))]
        started = [s for s in pending if (seed_dir(cfg, study, row, s) / "checkpoints" / "last.ckpt").is_file()]
        for group, resume in ((started, True), ([s for s in pending if s not in started], False)):
            if group:  # a killed job continues from its own last.ckpt; the others start fresh
                key = f"{row.name}/train" + ("_resumed" if resume else "")
                cmd = train_command(cfg, study, row, group, base, resume)
                wall[key] = run_command(cmd, cfg, log)
        for variant, step in study_evals(study, row):
            runs = [seed_dir(cfg, study, row, s) for s in todo]
            runs = [run for run in runs if not eval_done(run, variant, step)]
            if runs:
                cmd = eval_command(cfg, study, row, runs, variant, step)
                wall[f"{row.name}/eval_{eval_tag(variant, step)}"] = run_command(cmd, cfg, log)
    manifest = {
        "study": study.name,
        "scale": cfg.scale,
        "seeds": seeds,
        "trials": cfg.n_trials,
        "base": bases.get("pi05_base"),
        **({"base_pi0": bases["pi0_base"]} if "pi0_base" in bases else {}),
        "skipped_rows": skipped,
        "recorded_seeds": {name: kept for name, kept in recorded.items() if kept},
        "command": shlex.join(["python", "-m", "tau.experiments", *sys.argv[1:]]) if sys.argv[1:] else None,
        "this_invocation_wall_s": round(time.time() - t0, 1),
        "this_invocation_job_wall_s": {k: round(v, 1) for k, v in wall.items()},
    }
    if not cfg.dry_run:
        collect(study, cfg, manifest)
    return manifest
