"""`TauCheckpoint`: Lightning's ModelCheckpoint that also writes the safe inference checkpoint beside each file.

For every `checkpoints/step_XXXXXX.ckpt` and `checkpoints/last.ckpt` (Lightning's format, for
resuming this run) it writes `checkpoints/step_XXXXXX/` and `checkpoints/last/`: `model.safetensors`
(the weights that are saved in the .ckpt, i.e. the averaged ones under EMA, without the model's
training-only parts) and `config.json` (model spec, statistics, provenance); see
`tau.models.checkpoint`. Policies and eval load these directories, never a pickle.

A checkpoint is refused (`NonFiniteError`) when a weight is not finite, so the last checkpoint on
disk is always a good one.
"""

from __future__ import annotations

import datetime
import logging
import shutil
from pathlib import Path
from typing import Any

import lightning as L
import torch
from lightning.pytorch.callbacks import ModelCheckpoint

from tau.models.base import NonFiniteError
from tau.models.checkpoint import MODULE_PREFIX, is_inference_checkpoint, provenance, save_inference_checkpoint

log = logging.getLogger(__name__)


class TauCheckpoint(ModelCheckpoint):
    def __init__(self, *args: Any, export: bool = True, **kwargs: Any) -> None:
        """`export`: write the inference directory beside each .ckpt (the default)."""
        super().__init__(*args, **kwargs)
        self.export = export
        self._saved_state: dict[str, torch.Tensor] | None = None
        self._provenance: dict | None = None
        self._warned = False

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._provenance = provenance()  # git and the command line once, not at every save

    def on_save_checkpoint(self, trainer: L.Trainer, pl_module: L.LightningModule, checkpoint: dict) -> None:
        # Checkpoint callbacks run last (Lightning orders them so), so this is the state_dict the .ckpt gets.
        self._saved_state = checkpoint["state_dict"]

    def _save_checkpoint(self, trainer: L.Trainer, filepath: str) -> None:
        bad = [n for n, p in trainer.lightning_module.named_parameters() if not bool(torch.isfinite(p).all())]
        if bad:
            raise NonFiniteError(f"step {trainer.global_step}: weights {bad[:3]} are not finite; checkpoint not saved")
        super()._save_checkpoint(trainer, filepath)
        if self.export and trainer.is_global_zero and self._saved_state is not None:
            self._export(trainer, Path(filepath))
        self._saved_state = None

    def _remove_checkpoint(self, trainer: L.Trainer, filepath: str) -> None:
        super()._remove_checkpoint(trainer, filepath)
        export = Path(filepath).with_suffix("")
        if trainer.is_global_zero and is_inference_checkpoint(export):  # only what this callback wrote
            shutil.rmtree(export)

    def _export(self, trainer: L.Trainer, filepath: Path) -> None:
        module = trainer.lightning_module
        if not all(type(v) is torch.Tensor for v in self._saved_state.values()):
            if not self._warned:  # FSDP's sharded state dict: no single-file export during training
                log.warning("sharded state dict: the inference checkpoint is not written beside %s", filepath)
                self._warned = True
            return
        state = {k[len(MODULE_PREFIX) :]: v for k, v in self._saved_state.items() if k.startswith(MODULE_PREFIX)}
        save_inference_checkpoint(
            filepath.with_suffix(""),
            module.model,
            state_dict=state,
            stats=module.hparams.get("stats"),
            processor=module.hparams.get("processor"),  # the training data's Processor.to_dict()
            dataset=module.hparams.get("dataset"),
            provenance={
                **(self._provenance or provenance()),
                "step": trainer.global_step,
                "epoch": trainer.current_epoch,
                "training_checkpoint": filepath.name,
                # with "time" (fit start): the training's wall time, read from the file, not its mtime
                "saved_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds"),
            },
        )
