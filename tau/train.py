"""`train(cfg) -> (metrics, objects)`: the whole training run, called by the thin `train.py`.

1. Checks every config node (`tau.conf.check_train_config`) and the checkpoint to resume, before
   any data work: a wrong type or value, a missing or unreadable checkpoint, or a checkpoint of
   another size fails in seconds, naming the key or file.
2. Builds data, model (whatever `model._target_` names), callbacks, loggers and trainer; passes the
   data statistics into the model; fits (resuming when asked), validates. With `backbone.init=DIR`
   the checkpoint's norm stats are checked against the data's state / action dims once the
   DataModule is set up, before the model is built (`NormStatsDimError` names the key and both
   widths); matching stats are reported, and training normalizes with the data set's own statistics.
3. Always closes the loggers: "success", or "failed" when anything raised.

Returns the metrics so sweeps can optimize `optimized_metric`.

Resume (`ckpt_path`): null = fresh; a path = that Lightning checkpoint (explicitly named, so it may
come from any run); "last" = this run's `checkpoints/last.ckpt`, else that of the newest earlier run
of the same command (same overrides). When earlier runs exist but none of the same command, the run
stops and says which overrides differ (resume one explicitly, or start fresh with ckpt_path=null).
A last.ckpt that cannot be read falls back, with a warning, to the newest readable step_*.ckpt.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import hydra
import lightning as L
import yaml
from omegaconf import DictConfig, OmegaConf

from callbacks.run_artifacts import SaveRunArtifacts
from tau.conf import ConfigError, check_train_config, register_resolvers
from tau.models.checkpoint import (
    CheckpointError,
    check_same_size,
    check_state_fits,
    read_lightning_checkpoint,
    spec_differences,
)

log = logging.getLogger(__name__)
RESUME_IGNORED_OVERRIDES = ("ckpt_path=", "hydra.run.dir=", "hydra.sweep.dir=")


class ResumeError(RuntimeError):
    """ckpt_path=last cannot tell which run to continue."""


def _instantiate_group(cfg: DictConfig | None) -> list:
    if not cfg:
        return []
    return [
        hydra.utils.instantiate(node) for _, node in cfg.items() if isinstance(node, DictConfig) and "_target_" in node
    ]


def _same_command(overrides: list[str]) -> list[str]:
    return sorted(o for o in overrides if not o.startswith(RESUME_IGNORED_OVERRIDES))


# ------------------------------------------------------------------------------------ resume
def step_checkpoints(ckpt_dir: Path) -> list[Path]:
    """step_*.ckpt of a run, newest (highest step) first."""

    def step(p: Path) -> int:
        m = re.fullmatch(r"step_(\d+)", p.stem)
        return int(m.group(1)) if m else -1

    return sorted((p for p in ckpt_dir.glob("step_*.ckpt") if step(p) >= 0), key=step, reverse=True)


def first_readable(last: Path, trust_pickle: bool = False) -> tuple[Path, dict]:
    """`last`, or (with a warning) the newest readable step checkpoint beside it."""
    try:
        return last, read_lightning_checkpoint(last, trust_pickle=trust_pickle)
    except (CheckpointError, FileNotFoundError) as e:
        reason = str(e)
    for candidate in step_checkpoints(last.parent):
        try:
            ckpt = read_lightning_checkpoint(candidate, trust_pickle=trust_pickle)
        except (CheckpointError, FileNotFoundError) as e:
            log.warning("%s", e)
            continue
        log.warning("%s; falling back to the newest good step checkpoint %s", reason, candidate)
        return candidate, ckpt
    raise CheckpointError(f"{reason}; and no readable step_*.ckpt beside it in {last.parent}")


def find_resume_checkpoint(output_dir: Path, overrides: list[str] | None) -> Path | None:
    """`ckpt_path=last`: this run's last.ckpt, else that of the newest earlier run of the same command.

    "Same command" = a sibling run directory whose saved `.hydra/overrides.yaml` equals ours once
    ckpt_path and the run/sweep dirs are ignored. Sibling runs with checkpoints but other overrides
    raise `ResumeError` (a changed override never silently starts fresh).
    """
    own = output_dir / "checkpoints" / "last.ckpt"
    if own.exists() or step_checkpoints(own.parent):
        return own
    if overrides is None or not output_dir.parent.exists():
        return None
    want = _same_command(overrides)
    same, other = [], []
    for run in output_dir.parent.iterdir():
        last, saved = run / "checkpoints" / "last.ckpt", run / ".hydra" / "overrides.yaml"
        if run == output_dir or not saved.exists() or not (last.exists() or step_checkpoints(last.parent)):
            continue
        theirs = _same_command(yaml.safe_load(saved.read_text()) or [])
        (same if theirs == want else other).append((run, theirs, last))
    if same:
        return max(same, key=lambda r: r[0].stat().st_mtime)[2]
    if other:
        run, theirs, last = max(other, key=lambda r: r[0].stat().st_mtime)
        added = sorted(set(want) - set(theirs))
        dropped = sorted(set(theirs) - set(want))
        raise ResumeError(
            f"ckpt_path=last: no earlier run of this command in {output_dir.parent}. The newest run with "
            f"checkpoints, {run.name}, differs in its overrides (this command adds {added}, drops {dropped}). "
            f"Resume it explicitly with ckpt_path={last}, or start fresh with ckpt_path=null."
        )
    return None


def resolve_checkpoint(cfg: DictConfig, spec: dict) -> tuple[str | None, dict | None]:
    """(path to resume, its contents) from cfg.ckpt_path, checked against the model spec; before any data."""
    wanted = cfg.get("ckpt_path")
    trust = bool(cfg.get("trust_pickle", False))
    if wanted is None:
        return None, None
    if wanted == "last":
        overrides = None
        if hydra.core.hydra_config.HydraConfig.initialized():
            overrides = list(hydra.core.hydra_config.HydraConfig.get().overrides.task)
        found = find_resume_checkpoint(Path(cfg.paths.output_dir), overrides)
        if found is None:
            log.info("ckpt_path=last -> no checkpoint of this command yet; starting fresh")
            return None, None
        if found.is_dir():  # a sharded (FSDP) checkpoint: a directory only Lightning's strategy reads
            log.info("ckpt_path=last -> %s (sharded; loaded by the strategy, not checked here)", found)
            return str(found), None
        path, ckpt = first_readable(found, trust)
        log.info("ckpt_path=last -> %s", path)
    else:
        path = Path(wanted)
        if path.is_dir():
            log.info(
                "ckpt_path=%s is a directory (a sharded checkpoint): loaded by the strategy, not checked here", path
            )
            return str(path), None
        ckpt = read_lightning_checkpoint(path, trust_pickle=trust)
    saved = (ckpt.get("hyper_parameters") or {}).get("model")
    if not isinstance(saved, dict):
        raise CheckpointError(f"{path}: its hyper-parameters hold no model spec (not written by tau.module.TauModule)")
    check_same_size(saved, spec, path)
    return str(path), ckpt


# ------------------------------------------------------------------------------------ building
def check_model_choice() -> None:
    """`ablation=no_tactile` selects model=pi05; a command line that also names another model is a contradiction."""
    if not hydra.core.hydra_config.HydraConfig.initialized():
        return
    choices = hydra.core.hydra_config.HydraConfig.get().runtime.choices
    if choices.get("ablation") == "no_tactile" and choices.get("model") != "pi05":
        raise ConfigError(
            f"ablation=no_tactile is π0.5 (model=pi05), but model={choices.get('model')} was chosen; drop one of the two"
        )


def build_datamodule(cfg: DictConfig):
    dm = hydra.utils.instantiate(cfg.data)
    dm.prepare_data()
    dm.setup("fit")
    return dm


def check_init_norm_stats(spec: dict, dm) -> str | None:
    """`backbone.init=DIR`: the checkpoint's norm stats against the data's state / action dims, before the
    model is built (NormStatsDimError names the key and both widths); the start-up message, None without init.
    Matching stats are not applied: training normalizes with the data set's own statistics."""
    backbone = spec.get("backbone")
    init = backbone.get("init") if isinstance(backbone, dict) else None
    if not init:
        return None
    if backbone.get("init_norm_stats") == "ignore":
        message = f"backbone.init={init}: its norm stats are not checked (backbone.init_norm_stats=ignore)"
        log.info("%s", message)
        return message
    from datamodules.stats import NORM_KEYS
    from tau.checkpoints import check_init_norm_stats as check

    dims = {key: dm.normalizer.dim(key) for key in NORM_KEYS}
    heads = (backbone.get("vision") or {}).get("num_heads")
    message = check(init, dims, vision_num_heads=heads)
    log.info("%s", message)
    return message


def build_module(cfg: DictConfig, checked: dict, dm):
    """The LightningModule with the data statistics it must carry (saved in its hyper-parameters)."""
    from tau.module import TauModule, data_stats, dataset_record

    if cfg.data.tactile_size != cfg.backbone.image_size:
        raise ValueError(
            f"data.tactile_size={cfg.data.tactile_size} must equal backbone.image_size={cfg.backbone.image_size}: "
            "the touch encoder is a copy of the vision tower (same patch grid and position embeddings)"
        )
    return TauModule(
        model=checked["model"],
        optim=checked["optim"],
        stats=data_stats(dm),
        seed=int(cfg.seed),
        val_num_steps=cfg.get("val_num_steps"),
        dataset=dataset_record(dm),
        processor=dm.processor.to_dict(),
    )


def training_memory_estimate(model, batch_size: int):
    """Parameters, gradients, AdamW state and backbone activations (tau/backbone/memory.py); None without a
    backbone or without images (e.g. the analysis model `model=privileged`: the trace needs an image)."""
    from tau import sensors
    from tau.backbone import Pi05Model
    from tau.backbone.memory import estimate_for_model

    backbone = getattr(model, "backbone", None)
    if not isinstance(backbone, Pi05Model) or not model.cameras:
        return None
    tactile = getattr(model, "tactile", None)
    extra = 0 if tactile is None else sensors.NUM_SENSORS * tactile.tokens_per_sensor(backbone.config.num_image_tokens)
    return estimate_for_model(model, batch_size=batch_size, num_images=len(model.cameras), extra_prefix_tokens=extra)


def train(cfg: DictConfig) -> tuple[dict, dict]:
    register_resolvers()
    missing = sorted(OmegaConf.missing_keys(cfg))
    if missing:
        raise ConfigError(f"{', '.join(missing)}: a value is required (the config has ???)")
    checked = check_train_config(cfg)
    check_model_choice()
    ckpt_path, ckpt = resolve_checkpoint(cfg, checked["model"])
    L.seed_everything(cfg.seed, workers=True)
    callbacks = _instantiate_group(cfg.get("callbacks"))
    resolved = OmegaConf.to_container(cfg, resolve=True)
    for cb in callbacks:
        if isinstance(cb, SaveRunArtifacts):
            cb.run_config = resolved
    loggers = _instantiate_group(cfg.get("logger"))
    status = "failed"
    try:
        trainer: L.Trainer = hydra.utils.instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False)
        for lg in loggers:
            lg.log_hyperparams({"config": resolved})
        dm = build_datamodule(cfg)
        check_init_norm_stats(checked["model"], dm)
        module = build_module(cfg, checked, dm)
        estimate = training_memory_estimate(module.model, int(cfg.data.batch_size))
        if estimate is not None:
            log.info(estimate.format())
        if ckpt is not None:
            check_state_fits(
                module, ckpt, ckpt_path, spec_differences(ckpt["hyper_parameters"]["model"], checked["model"])
            )
            del ckpt
        objects = {"cfg": cfg, "datamodule": dm, "model": module, "trainer": trainer}
        if cfg.get("train", True):
            weights_only = not cfg.get("trust_pickle", False)
            trainer.fit(module, datamodule=dm, ckpt_path=ckpt_path, weights_only=weights_only)
        metrics = {k: float(v) for k, v in trainer.callback_metrics.items()}
        if cfg.get("test_after_fit", True) and not trainer.fast_dev_run:
            val = trainer.validate(module, datamodule=dm, verbose=False)
            metrics.update({k: float(v) for k, v in (val[0] if val else {}).items()})
        status = "success"
    finally:
        for lg in loggers:
            finalize = getattr(lg, "finalize", None)
            if finalize is not None:
                finalize(status)
        _close_wandb(loggers, status)
    return metrics, objects


def _close_wandb(loggers: list, status: str) -> None:
    if any(type(lg).__name__ == "WandbLogger" for lg in loggers):
        import wandb

        wandb.finish(exit_code=0 if status == "success" else 1)
