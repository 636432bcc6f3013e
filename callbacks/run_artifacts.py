"""Saves the resolved run config and the data statistics beside every checkpoint.

A checkpoint directory then holds everything needed to rebuild and run the policy on new data:
`config.yaml` (resolved), `norm_stats.json` (the data set's LeRobot stats.json: quantiles, mean,
std of every feature) and `tau_stats.json` (tactile scales, c̄ per offset). The same payload is embedded in each .ckpt under "tau_run",
so a copied checkpoint alone is self-describing.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import lightning as L
import yaml


def atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


class SaveRunArtifacts(L.Callback):
    """`run_config` (the resolved config as a dict) is set by `train()` before fitting."""

    def __init__(self) -> None:
        self.run_config: dict | None = None

    def _payload(self, trainer: L.Trainer) -> dict:
        dm = trainer.datamodule
        has_stats = dm is not None and getattr(dm, "reader", None) is not None
        return {
            "config": self.run_config,
            "norm_stats": dm.stats if has_stats else None,
            "tau_stats": dm.tau_stats if has_stats else None,
        }

    def _write(self, trainer: L.Trainer) -> None:
        ckpt_cb = trainer.checkpoint_callback
        if ckpt_cb is None or not getattr(ckpt_cb, "dirpath", None) or not trainer.is_global_zero:
            return
        out = Path(ckpt_cb.dirpath)
        out.mkdir(parents=True, exist_ok=True)
        payload = self._payload(trainer)
        if payload["config"] is not None:
            atomic_write_text(out / "config.yaml", yaml.safe_dump(payload["config"], sort_keys=False))
        for name in ("norm_stats", "tau_stats"):
            if payload[name] is not None:
                atomic_write_text(out / f"{name}.json", json.dumps(payload[name], indent=2))

    def on_fit_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        self._write(trainer)

    def on_save_checkpoint(self, trainer: L.Trainer, pl_module: L.LightningModule, checkpoint: dict) -> None:
        checkpoint["tau_run"] = self._payload(trainer)
        self._write(trainer)
