"""`TauModule`: the Lightning wrapper around any model of the seam (training loop, optimizer, validation metrics).

The model is whatever `model["_target_"]` names (`tau.models.base`); the module never looks inside
it. Its hyper-parameters are plain data (the model spec, the optimizer config, the data statistics,
the seed), so a training checkpoint loads with `torch.load(weights_only=True)`.

Reproducible resume: the flow-matching noise and time of step s are drawn from a generator seeded
with (seed, s, rank), so a run resumed from a checkpoint continues the same loss trajectory.

Nothing non-finite passes silently: every batch is checked (the keys the model reads), a
non-finite loss or gradient norm stops training before the optimizer step (`NonFiniteError`,
naming the step, the terms and the last good checkpoint), and checkpoints refuse non-finite weights.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import lightning as L
import torch

from datamodules.datamodule import ACTION_KEY, PASSTHROUGH_KEYS, STATE_KEY
from datamodules.stats import Normalizer
from tau.conf import build_config
from tau.metrics import MaskedActionMSE
from tau.models.base import NonFiniteError, build_model, check_batch, count_parameters, is_training_only
from tau.optim import OptimConfig, build_optimizer

log = logging.getLogger(__name__)
VAL_SEED_OFFSET = 10_000_000  # validation batch i draws its noise as "step" VAL_SEED_OFFSET + i


def step_generator(seed: int, step: int, rank: int, device: torch.device) -> torch.Generator:
    gen = torch.Generator(device=device)
    gen.manual_seed((seed * 1_000_003 + step * 8191 + rank) % (2**63 - 1))
    return gen


def dataset_record(dm) -> dict[str, Any]:
    """The training data's root and, for a TacAura-Sim data set, its env record (eval renders the same scene)."""
    from tau.sim.collect import read_env_record

    root = dm.config.root
    sim = Path(root) / "meta" / "tau_sim.json"
    return {"root": str(root), "sim_env": read_env_record(root) if sim.is_file() else None}


def data_stats(dm) -> dict[str, Any]:
    """The statistics a model and its policy carry: normalization, action mean, tactile scales, c̄ per offset,
    state/action min and max, and the privileged object state's mean and std when the data set records it."""
    out = {
        "norm_stats": dm.normalizer.to_dict(),
        "action_mean": [float(v) for v in dm.stats["action"]["mean"]],
        "tactile_scale": [float(v) for v in dm.tau_stats["tactile_scale"]],
        "cbar_per_offset": [None if v is None else float(v) for v in dm.tau_stats["cbar_per_offset"]],
        # per-dim range of state and action (ForceFlow†'s min-max normalization)
        "minmax": {k: {q: [float(v) for v in dm.stats[k][q]] for q in ("min", "max")} for k in (STATE_KEY, ACTION_KEY)},
    }
    privileged = PASSTHROUGH_KEYS["privileged"]  # TacAura-Sim's object state (model=privileged input_norm=zscore)
    if privileged in dm.stats:
        out["privileged"] = {q: [float(v) for v in dm.stats[privileged][q]] for q in ("mean", "std")}
    return out


class TauModule(L.LightningModule):
    def __init__(
        self,
        model: Mapping[str, Any],
        optim: Mapping[str, Any] | None = None,
        stats: Mapping[str, Any] | None = None,
        seed: int = 0,
        val_num_steps: int | None = None,
        dataset: Mapping[str, Any] | None = None,
        processor: Mapping[str, Any] | None = None,
    ) -> None:
        """dataset: what the inference checkpoint records about the training data (e.g. TacAura-Sim's env);
        processor: the training data's `tau.processor.Processor.to_dict()`, what the policy runs."""
        super().__init__()
        self.save_hyperparameters(logger=False)
        self.model = build_model(model)
        if stats is not None:
            self.model.set_data_stats(stats)
        self.optim_config: OptimConfig = build_config(OptimConfig, optim, "optim")
        self.val_mse = MaskedActionMSE(self.model.action_horizon, self.model.action_dim)
        self.val_mse_mean = MaskedActionMSE(self.model.action_horizon, self.model.action_dim)
        self.normalizer = Normalizer.from_dict(stats["norm_stats"]) if stats and stats.get("norm_stats") else None
        if self.normalizer is not None:
            self.normalizer.check_dim(ACTION_KEY, self.model.action_dim)
        action_mean = (stats or {}).get("action_mean")
        self.register_buffer("action_mean_normalized", self._normalized_action_mean(action_mean), persistent=False)

    def _normalized_action_mean(self, action_mean: list[float] | None) -> torch.Tensor:
        """The mean predictor's output in normalized units (a baseline for the action MSE)."""
        if action_mean is None or self.normalizer is None:
            return torch.zeros(self.model.action_dim)
        return self.normalizer.normalize(ACTION_KEY, torch.tensor(action_mean, dtype=torch.float32))

    def parameter_counts(self) -> dict[str, int]:
        """Parameters trained vs kept at inference (the model without its training-only parts)."""
        inference = sum(
            p.numel() for k, p in self.model.named_parameters() if not is_training_only(k, self.model.training_only)
        )
        return {"training": count_parameters(self.model), "inference": inference}

    def on_fit_start(self) -> None:
        counts = self.parameter_counts()
        log.info("parameters: %s in training, %s at inference", f"{counts['training']:,}", f"{counts['inference']:,}")

    # ------------------------------------------------------------------ training
    def _noise_and_time(self, batch: dict, step: int):
        gen = step_generator(self.hparams.seed, step, self.global_rank, self.device)
        return self.model.sample_noise_and_time(len(batch["task"]), gen)

    def _log_terms(self, out: dict, split: str, batch_size: int) -> None:
        self.log(
            f"{split}/loss", out["total"], prog_bar=split == "train", batch_size=batch_size, sync_dist=split != "train"
        )
        for name, value in out.items():
            if name != "total" and isinstance(value, torch.Tensor) and value.ndim == 0:
                self.log(
                    f"{split}/{name}",
                    value,
                    prog_bar=split == "train" and name == "ssl",
                    batch_size=batch_size,
                    sync_dist=split != "train",
                )

    def training_step(self, batch: dict, batch_idx: int) -> dict:
        check_batch(batch, self.model.batch_keys)
        noise, time = self._noise_and_time(batch, self.global_step)
        out = self.model.compute_loss(batch, noise=noise, time=time)
        self._stop_unless_finite(out)
        self._log_terms(out, "train", len(batch["task"]))
        diag = {k: v for k, v in out.items() if k != "total" and not (isinstance(v, torch.Tensor) and v.ndim == 0)}
        return {"loss": out["total"], "diag": {**diag, "time": time, "future_is_pad": batch.get("future_is_pad")}}

    def _stop_unless_finite(self, out: dict) -> None:
        bad = not bool(torch.isfinite(out["total"].detach()).all())
        if self.trainer.world_size > 1:  # every rank stops together (a rank alone would hang the others)
            bad = self.trainer.strategy.reduce_boolean_decision(bad, all=False)
        if bad:
            terms = {k: float(v.detach()) for k, v in out.items() if isinstance(v, torch.Tensor) and v.ndim == 0}
            raise NonFiniteError(
                f"step {self.global_step}: the training loss is not finite ({terms}); training stopped before "
                f"the optimizer step. {self._last_good()}"
            )

    def on_before_optimizer_step(self, optimizer) -> None:
        grads = [p.grad for p in self.parameters() if p.grad is not None]
        if not grads:
            return
        norm = torch.nn.utils.get_total_norm(grads)
        self.log("train/grad_norm", norm, batch_size=1)
        if self.trainer.precision == "16-mixed":  # the grad scaler skips inf steps itself
            return
        bad = not bool(torch.isfinite(norm))
        if self.trainer.world_size > 1:
            bad = self.trainer.strategy.reduce_boolean_decision(bad, all=False)
        if bad:
            names = [n for n, p in self.named_parameters() if p.grad is not None and not torch.isfinite(p.grad).all()]
            what = (
                f"non-finite gradients in {len(names)} tensors (first: {names[:3]})"
                if names
                else f"the gradient norm is {float(norm)} although every gradient is finite (the weights diverged)"
            )
            raise NonFiniteError(
                f"step {self.global_step}: {what}; training stopped before the optimizer step. {self._last_good()}"
            )

    def _last_good(self) -> str:
        cb = self.trainer.checkpoint_callback
        last = getattr(cb, "last_model_path", "") if cb is not None else ""
        return f"The last good checkpoint is {last}." if last else "No checkpoint was saved before this step."

    # ------------------------------------------------------------------ validation
    def validation_step(self, batch: dict, batch_idx: int) -> None:
        check_batch(batch, self.model.batch_keys)
        # Fixed noise per validation batch, so validation numbers are comparable across steps and runs.
        noise, time = self._noise_and_time(batch, VAL_SEED_OFFSET + batch_idx)
        out = self.model.compute_loss(batch, noise=noise, time=time)
        self._log_terms(out, "val", len(batch["task"]))
        pred = self.model.predict_action(batch, noise=noise, num_steps=self.hparams.val_num_steps)  # (B, H, A)
        valid = ~batch["action_is_pad"]
        self.val_mse.update(pred, batch["actions"], valid)
        self.val_mse_mean.update(self.action_mean_normalized.expand_as(batch["actions"]), batch["actions"], valid)

    def on_validation_epoch_end(self) -> None:
        per_step, per_dim, total = self.val_mse.compute()
        _, _, baseline = self.val_mse_mean.compute()
        self.log("val/action_mse", total, prog_bar=True)
        self.log("val/action_mse_mean_predictor", baseline)
        for i, v in enumerate(per_dim):
            self.log(f"val/action_mse_dim/{i}", v)
        for h, v in enumerate(per_step):
            self.log(f"val/action_mse_step/{h}", v)
        self.val_mse.reset()
        self.val_mse_mean.reset()

    # ------------------------------------------------------------------ optimization
    def configure_optimizers(self):
        params = [p for p in self.parameters() if p.requires_grad]
        optimizer, scheduler = build_optimizer(params, self.optim_config, self.trainer.max_steps)
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step", "frequency": 1}}
