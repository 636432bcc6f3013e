"""Checkpoints: the safe inference format (safetensors + JSON) and checked reading of training checkpoints.

Inference checkpoint, a directory (written by `callbacks.TauCheckpoint` beside every Lightning
checkpoint: `checkpoints/step_XXXXXX/` and `checkpoints/last/`):

    model.safetensors   the model's state dict without its `training_only` parts (no pickle)
    config.json         {"format": "tau-inference-checkpoint", "format_version": 1,
                         "model": {"_target_": "<dotted class>", ...its config dataclass as plain data},
                         "training_only": [prefixes left out of the weights],
                         "processor": Processor.to_dict() (`tau/processor.py`: the training data's
                                      transforms the policy runs) | null (none given, e.g. `convert --to tau`:
                                      `tau.policy` builds it from "stats"),
                         "stats": {"norm_stats": Normalizer.to_dict(), "action_mean": [A],
                                   "tactile_scale": [3], "cbar_per_offset": [...]} | null,
                         "dataset": {"root": str, "sim_env": TacAura-Sim env record | null} | null,
                         "parameters": {"inference": N},
                         "provenance": {"commit", "dirty", "command", "overrides", "time", "step", ...}}

`load_inference_checkpoint(dir)` builds the model its config names with `training=False` (the
training-only parts are never built) and loads the weights strictly. Nothing is unpickled.

Training checkpoints (Lightning `.ckpt`, for resuming) hold plain data besides tensors (the
hyper-parameters are the model spec, the optimizer config and the statistics), so they load with
`torch.load(weights_only=True)`; `trust_pickle=True` is the explicit opt-in for full pickles of a
trusted origin. Every read names the file it failed on.
"""

from __future__ import annotations

import datetime
import json
import logging
import math
import os
import shlex
import shutil
import subprocess
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch

from tau.models.base import BaseModel, build_model, count_parameters, is_training_only, model_spec

log = logging.getLogger(__name__)

FORMAT, FORMAT_VERSION = "tau-inference-checkpoint", 1
WEIGHTS, CONFIG = "model.safetensors", "config.json"
MODULE_PREFIX = "model."  # the LightningModule holds the model as `self.model`


class CheckpointError(ValueError):
    """A checkpoint that cannot be read or does not fit; the message names the file."""


# ------------------------------------------------------------------------------------ provenance
def provenance(**extra: Any) -> dict[str, Any]:
    """Where a checkpoint comes from: the code's git commit, the command line, the overrides, the time."""
    repo = Path(__file__).resolve().parents[2]
    commit = _git(repo, "rev-parse", "HEAD")
    status = _git(repo, "status", "--porcelain", "--untracked-files=no")
    overrides = None
    try:
        from hydra.core.hydra_config import HydraConfig

        if HydraConfig.initialized():
            overrides = list(HydraConfig.get().overrides.task)
    except (ImportError, ValueError):
        pass
    return {
        "commit": commit,
        "dirty": None if status is None else bool(status.strip()),
        "command": shlex.join([Path(sys.executable).name, *sys.argv]),
        "overrides": overrides,
        "time": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "torch": torch.__version__,
        **extra,
    }


def _git(repo: Path, *args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


# ------------------------------------------------------------------------------------ writing
def check_finite_weights(state: Mapping[str, torch.Tensor], where: str) -> None:
    for key, value in state.items():
        if value.is_floating_point() and not bool(torch.isfinite(value).all()):
            raise CheckpointError(f"{where}: weight {key} has non-finite values; refusing to save it")


def save_inference_checkpoint(
    out: str | Path,
    model: BaseModel,
    *,
    state_dict: Mapping[str, torch.Tensor] | None = None,
    stats: Mapping | None = None,
    processor: Mapping | None = None,
    provenance: Mapping | None = None,
    dataset: Mapping | None = None,
) -> Path:
    """Writes `out/{model.safetensors,config.json}` atomically; `state_dict` defaults to the model's own."""
    from safetensors.torch import save_file

    out = Path(out)
    state = dict(model.state_dict() if state_dict is None else state_dict)
    state = {k: v for k, v in state.items() if not is_training_only(k, model.training_only)}
    check_finite_weights(state, str(out))
    config = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "model": model_spec(model),
        "training_only": list(model.training_only),
        "processor": None if processor is None else dict(processor),  # the shared processor's to_dict()
        "stats": None if stats is None else dict(stats),
        "dataset": None if dataset is None else dict(dataset),
        "parameters": {"inference": int(sum(v.numel() for v in state.values()))},
        "provenance": dict(provenance or {}),
    }
    text = json.dumps(config, indent=1, allow_nan=False) + "\n"
    tensors = _unshared({k: v.detach().cpu().contiguous() for k, v in state.items()})

    def write(tmp: Path) -> None:
        save_file(tensors, str(tmp / WEIGHTS), metadata={"format": "pt"})
        (tmp / CONFIG).write_text(text)

    atomic_directory(out, write)
    return out


def _unshared(tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """safetensors refuses tensors that share storage (e.g. tied weights): copy the repeats."""
    seen: set[int] = set()
    out = {}
    for key, t in tensors.items():
        ident = t.untyped_storage().data_ptr()
        out[key] = t.clone() if ident in seen else t
        seen.add(ident)
    return out


def atomic_directory(out: Path, write: Callable[[Path], None]) -> None:
    """`write(tmp)` fills a temporary sibling that then replaces `out`; `out` must be ours or absent."""
    if out.exists() and not is_inference_checkpoint(out):
        raise CheckpointError(f"{out} exists and is not a τ inference checkpoint; refusing to overwrite it")
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    try:
        write(tmp)
        if out.exists():
            old = out.with_name(f".{out.name}.old-{os.getpid()}")
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old)
        else:
            os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def is_inference_checkpoint(path: Path) -> bool:
    return path.is_dir() and set(os.listdir(path)) <= {WEIGHTS, CONFIG} and (path / CONFIG).is_file()


# ------------------------------------------------------------------------------------ reading
def read_config(path: str | Path) -> dict:
    """config.json of an inference checkpoint directory, checked."""
    file = Path(path) / CONFIG
    if not file.is_file():
        raise FileNotFoundError(f"{file}: no such file (an inference checkpoint is a directory with {CONFIG})")
    try:
        config = json.loads(file.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise CheckpointError(f"{file}: not valid JSON ({e})") from None
    if not isinstance(config, dict) or config.get("format") != FORMAT:
        raise CheckpointError(f"{file}: not a τ inference checkpoint config (expected format {FORMAT!r})")
    if config.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{file}: format_version {config.get('format_version')!r}; this code reads {FORMAT_VERSION}"
        )
    if not isinstance(config.get("model"), dict):
        raise CheckpointError(f"{file}: no 'model' spec")
    return config


def load_inference_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> tuple[BaseModel, dict]:
    """(model in eval mode without its training-only parts, config.json) from a checkpoint directory."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    path = Path(path)
    config = read_config(path)
    try:
        model = build_model(config["model"], training=False)
    except (ValueError, TypeError) as e:
        raise CheckpointError(f"{path / CONFIG}: its model spec does not build ({e})") from None
    file = path / WEIGHTS
    if not file.is_file():
        raise FileNotFoundError(f"{file}: no such file")
    try:
        state = load_file(str(file), device=str(device))
    except (SafetensorError, OSError, ValueError) as e:
        raise CheckpointError(f"{file}: not a readable safetensors file ({e})") from None
    load_weights(model, state, file)
    return model.to(device).eval(), config


def load_weights(model: BaseModel, state: Mapping[str, torch.Tensor], file: Path | str) -> None:
    """Strict load with one short message for missing, unexpected and mis-shaped keys."""
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [k for k in own if k in state and tuple(own[k].shape) != tuple(state[k].shape)]
    if missing or unexpected or shapes:
        raise CheckpointError(
            f"{file}: the weights do not fit the model its config builds: "
            + _summary(missing=missing, unexpected=unexpected, mis_shaped=shapes)
        )
    model.load_state_dict(state, strict=True)


def _summary(**groups: list[str]) -> str:
    parts = []
    for name, keys in groups.items():
        if keys:
            head = ", ".join(keys[:3]) + (f", ... ({len(keys)} in all)" if len(keys) > 3 else "")
            parts.append(f"{len(keys)} {name.replace('_', '-')} ({head})")
    return "; ".join(parts)


def read_lightning_checkpoint(path: str | Path, *, trust_pickle: bool = False) -> dict:
    """A Lightning `.ckpt`, memory-mapped, weights-only unless `trust_pickle`; errors name the file."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    if path.stat().st_size == 0:
        raise CheckpointError(f"{path}: empty file (0 bytes), not a checkpoint")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=not trust_pickle, mmap=True)
    except Exception as e:  # torch raises RuntimeError, UnpicklingError, EOFError, ... for bad files
        if not trust_pickle and "weights_only" in str(e).lower():
            raise CheckpointError(
                f"{path}: holds pickled objects beyond tensors and plain data, so it is not loaded "
                f"(weights only). If you trust its origin, opt in with trust_pickle=true. ({str(e).splitlines()[0]})"
            ) from None
        raise CheckpointError(f"{path}: not a readable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(ckpt, dict) or "state_dict" not in ckpt:
        raise CheckpointError(f"{path}: not a Lightning checkpoint (no state_dict)")
    return ckpt


def model_from_lightning_checkpoint(ckpt: Mapping, path: Path | str) -> tuple[BaseModel, dict | None]:
    """(inference model, stats) from a `.ckpt` written by `TauModule`; training-only weights are skipped."""
    hparams = ckpt.get("hyper_parameters") or {}
    if "model" not in hparams or not isinstance(hparams["model"], Mapping):
        raise CheckpointError(f"{path}: its hyper-parameters hold no model spec (not written by tau.module.TauModule)")
    model = build_model(hparams["model"], training=False)
    state = {
        k[len(MODULE_PREFIX) :]: v
        for k, v in ckpt["state_dict"].items()
        if k.startswith(MODULE_PREFIX) and not is_training_only(k[len(MODULE_PREFIX) :], model.training_only)
    }
    load_weights(model, state, path)
    return model.eval(), hparams.get("stats")


# ------------------------------------------------------------------------------------ compatibility
def spec_differences(saved: Any, wanted: Any, prefix: str = "model") -> list[str]:
    """`key: checkpoint X, config Y` for every leaf where two specs differ."""
    if isinstance(saved, Mapping) and isinstance(wanted, Mapping):
        out = []
        for key in sorted(set(saved) | set(wanted), key=str):
            a, b = saved.get(key, "<absent>"), wanted.get(key, "<absent>")
            out += spec_differences(a, b, f"{prefix}.{key}")
        return out
    if isinstance(saved, float) and isinstance(wanted, float) and math.isclose(saved, wanted):
        return []
    return [] if saved == wanted else [f"{prefix}: checkpoint {saved!r}, config {wanted!r}"]


def check_same_size(saved_spec: Mapping, wanted_spec: Mapping, path: Path | str) -> None:
    """The one mismatch that cannot resume, said plainly: a different backbone size."""
    a = (saved_spec.get("backbone") or {}).get("size_name")
    b = (wanted_spec.get("backbone") or {}).get("size_name")
    if a != b:
        raise CheckpointError(f"{path}: the checkpoint is size {a}; the config asks for {b}")
    if saved_spec.get("_target_") != wanted_spec.get("_target_"):
        raise CheckpointError(
            f"{path}: the checkpoint is a {saved_spec.get('_target_')}; the config asks for {wanted_spec.get('_target_')}"
        )


def check_state_fits(module: torch.nn.Module, ckpt: Mapping, path: Path | str, differences: list[str]) -> None:
    """Before resuming: the checkpoint's weights have this module's keys and shapes."""
    own = module.state_dict()
    state = ckpt["state_dict"]
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    shapes = [k for k in own if k in state and tuple(own[k].shape) != tuple(state[k].shape)]
    if missing or unexpected or shapes:
        why = "; ".join(differences[:5]) or "the model code changed"
        raise CheckpointError(
            f"{path}: its weights do not fit the model this config builds ({why}): "
            + _summary(missing=missing, unexpected=unexpected, mis_shaped=shapes)
        )
    if differences:
        log.warning("%s: resuming with a model config that differs from the checkpoint's: %s", path, differences)


def count_inference_parameters(model: BaseModel) -> int:
    return sum(v.numel() for k, v in model.named_parameters() if not is_training_only(k, model.training_only))


__all__ = [
    "CONFIG",
    "FORMAT",
    "FORMAT_VERSION",
    "WEIGHTS",
    "CheckpointError",
    "check_same_size",
    "check_state_fits",
    "count_inference_parameters",
    "count_parameters",
    "load_inference_checkpoint",
    "model_from_lightning_checkpoint",
    "provenance",
    "read_config",
    "read_lightning_checkpoint",
    "save_inference_checkpoint",
    "spec_differences",
]
