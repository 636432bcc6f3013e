"""Typed configs: every node of conf/ has a schema, checked before any data work.

- `build_config(cls, values, where)`: a config dataclass from plain values, typed by OmegaConf's
  structured configs (`enabled=flase`, `weight=0.3x`, `offsets=abc|3|[3.5,6]` are errors that name
  the key and the expected type), then `__post_init__` checks the values. Unknown keys are errors
  with a "did you mean".
- `register_schemas()`: Hydra's ConfigStore gets the schemas of the composed configs, so that
  defaults come from the dataclasses (one source per number) and types are checked while Hydra
  composes: `train_schema` (the root of conf/train.yaml: `ssl` = `tau.ssl.SSLConfig`, `optim` =
  `tau.optim.OptimConfig`), `backbone_size/<size>` (`tau.backbone.config.SIZES`, the nodes
  conf/backbone/*.yaml start from), `model_schema/<name>` (the config dataclass of each built-in
  model) and `eval_schema` (the root of conf/eval.yaml, from `tau.sim.evaluate.EvalConfig`, so the
  evaluator's fields appear as they are added).
- `check_train_config(cfg)`: what composition cannot check (values, the model class's own config,
  the data config, the Trainer's arguments), run first thing in `tau.train.train`.
"""

from __future__ import annotations

import dataclasses
import difflib
import inspect
import types
import typing
from collections.abc import Mapping
from typing import Any

from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf, errors, open_dict

from tau.ssl import VIEWS


class ConfigError(ValueError):
    """A config value of the wrong type or out of range; the message names the key."""


# ------------------------------------------------------------------------------------ resolvers
def view_cameras(view: str) -> list[str]:
    """ssl.view -> the supervision camera(s) whose future frames are the SSL targets."""
    if view not in VIEWS:
        raise ValueError(f"ssl.view={view!r}: expected one of {tuple(VIEWS)}")
    return list(VIEWS[view])


def dart_suffix(dart_std: float) -> str:
    """data.generator.dart_std -> the cache directory's suffix: "" without DART noise (the sets collected
    before the switch keep their names), "-dart<std>" with it."""
    std = float(dart_std)
    if std < 0:
        raise ValueError(f"data.generator.dart_std={dart_std}: expected >= 0 (rad)")
    return f"-dart{std:g}" if std else ""


def register_resolvers() -> None:
    """Idempotent; called by train.py / eval.py and by tests before a config is resolved."""
    if not OmegaConf.has_resolver("tau_view_cameras"):
        OmegaConf.register_new_resolver("tau_view_cameras", view_cameras)
    if not OmegaConf.has_resolver("tau_dart_suffix"):
        OmegaConf.register_new_resolver("tau_dart_suffix", dart_suffix)


# ------------------------------------------------------------------------------------ typed build
def writable(node: DictConfig | ListConfig) -> DictConfig | ListConfig:
    """Clears the read-only flag that frozen dataclasses put on their nodes (recursively)."""
    OmegaConf.set_readonly(node, None)
    for key in node if isinstance(node, DictConfig) else range(len(node)):
        child = node._get_node(key)
        if isinstance(child, (DictConfig, ListConfig)):
            writable(child)
    return node


def structured(obj: Any) -> DictConfig:
    """A writable structured node of a dataclass (type or instance)."""
    return writable(OmegaConf.structured(obj))


def type_name(hint: Any) -> str:
    if hint is type(None):
        return "None"
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        return " | ".join(type_name(a) for a in args)
    if origin is not None:
        return f"{getattr(origin, '__name__', origin)}[{', '.join(type_name(a) for a in args)}]"
    return getattr(hint, "__name__", str(hint))


def _field_hint(cls: type, dotted: str) -> Any:
    """The annotation of `a.b[0].c` inside dataclass `cls` (None when it cannot be found)."""
    hint: Any = cls
    for part in dotted.replace("]", "").replace("[", ".").split("."):
        if part.isdigit():
            args = typing.get_args(hint)
            hint = args[0] if args else Any
            continue
        if typing.get_origin(hint) in (typing.Union, types.UnionType):
            hint = next(a for a in typing.get_args(hint) if a is not type(None))
        if not dataclasses.is_dataclass(hint):
            return None
        hint = typing.get_type_hints(hint).get(part)
        if hint is None:
            return None
    return hint


def _unknown_key_message(cls: type, where: str, key: str) -> str:
    parent, _, leaf = key.rpartition(".")
    owner = _field_hint(cls, parent) if parent else cls
    known = [f.name for f in dataclasses.fields(owner)] if dataclasses.is_dataclass(owner) else []
    hint = difflib.get_close_matches(leaf, known, n=1)
    suffix = f" (did you mean {hint[0]!r}?)" if hint else f"; known: {sorted(known)}"
    return f"{where}.{key}: unknown key{suffix}"


def _format_error(cls: type, where: str, e: errors.OmegaConfBaseException, values: Any) -> str:
    key = str(e.full_key or e.key or "")
    if isinstance(e, errors.ConfigKeyError):
        return _unknown_key_message(cls, where, key)
    value = OmegaConf.select(OmegaConf.create(values), key, default=getattr(e, "value", None))
    hint = _field_hint(cls, key)
    expected = f"expected {type_name(hint)}" if hint is not None else str(e.msg).splitlines()[0]
    if isinstance(value, (DictConfig, ListConfig)):
        value = OmegaConf.to_container(value)
    return f"{where}.{key}={value!r}: {expected}"


def build_config(cls: type, values: Mapping | DictConfig | None, where: str):
    """`cls(**values)` with every value typed (OmegaConf structured merge) and then checked (`__post_init__`)."""
    if isinstance(values, DictConfig):
        values = OmegaConf.to_container(values, resolve=True)
    values = dict(values or {})
    try:
        merged = OmegaConf.merge(structured(cls), values)
        return OmegaConf.to_object(merged)
    except errors.OmegaConfBaseException as e:
        raise ConfigError(_format_error(cls, where, e, values)) from None
    except (ValueError, TypeError) as e:
        msg = str(e)
        raise ConfigError(msg if msg.startswith(where.split(".")[0]) else f"{where}: {msg}") from None


# ------------------------------------------------------------------------------------ schemas
def _paths_schema() -> type:
    return dataclasses.make_dataclass("PathsSchema", [("output_dir", str, MISSING), ("cache_dir", str, MISSING)])


def train_schema() -> type:
    """The root of conf/train.yaml. Run-level values live in train.yaml; component defaults in their dataclasses."""
    from tau.optim import OptimConfig
    from tau.ssl import SSLConfig

    fields = [
        ("task_name", str, MISSING),
        ("tags", list[str], dataclasses.field(default_factory=list)),
        ("seed", int, MISSING),
        ("ssl", SSLConfig, dataclasses.field(default_factory=SSLConfig)),
        ("optim", OptimConfig, dataclasses.field(default_factory=OptimConfig)),
        ("backbone", Any, MISSING),
        ("model", Any, MISSING),
        ("data", Any, MISSING),
        ("trainer", Any, MISSING),
        ("logger", Any, None),
        ("callbacks", Any, None),
        ("paths", _paths_schema(), MISSING),
        ("ckpt_path", str | None, None),
        ("trust_pickle", bool, False),
        ("train", bool, True),
        ("test_after_fit", bool, True),
        ("optimized_metric", str | None, None),
        ("val_num_steps", int | None, None),
    ]
    return dataclasses.make_dataclass("TrainSchema", fields)


def eval_schema() -> type:
    """The root of conf/eval.yaml: every field of `tau.sim.evaluate.EvalConfig` (typed, defaults) + the run keys."""
    from tau.sim.evaluate import EvalConfig

    hints = typing.get_type_hints(EvalConfig)
    # A str field may be given as a list on the command line (tasks=[a,b]; Hydra reads tasks=a,b as a sweep):
    # Any here, joined with "," by tau.eval.eval_config.
    fields = [
        (f.name, Any if hints[f.name] is str else _omegaconf_type(hints[f.name]), dataclasses.field(default=f.default))
        for f in dataclasses.fields(EvalConfig)
    ]
    fields += [("task_name", str, MISSING), ("paths", _paths_schema(), MISSING)]
    return dataclasses.make_dataclass("EvalSchema", fields)


def _omegaconf_type(hint: Any) -> Any:
    """Types OmegaConf checks (primitives, Optional of them, lists of them); anything else is Any."""
    primitives = (int, float, bool, str)
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if hint in primitives:
        return hint
    if origin in (typing.Union, types.UnionType) and len(args) == 2 and type(None) in args:
        inner = next(a for a in args if a is not type(None))
        return inner | None if inner in primitives else Any
    if origin in (list, tuple) and args and args[0] in primitives:
        return list[args[0]]
    return Any


def model_schema(cls: type) -> DictConfig:
    """A built-in model's config dataclass as a node, with `_target_` and the linked fields set by its yaml."""
    node = structured(cls.config_class)
    with open_dict(node):
        node["_target_"] = MISSING
    for name in cls.linked_fields:  # an interpolation merges only onto an unset node
        node[name] = MISSING
    return node


def register_schemas() -> None:
    """Idempotent; before Hydra composes (train.py, eval.py, tests)."""
    from hydra.core.config_store import ConfigStore

    import tau.models  # noqa: F401  (registers the built-in models)
    from tau.backbone.config import SIZES
    from tau.models.base import MODELS

    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=train_schema())
    cs.store(name="eval_schema", node=eval_schema())
    for size, config in SIZES.items():
        cs.store(group="backbone_size", name=size, node=structured(config))
    for cls in MODELS.values():
        if cls.name:
            cs.store(group="model_schema", name=cls.name, node=model_schema(cls))


# ------------------------------------------------------------------------------------ run checks
def check_trainer(node: Mapping) -> None:
    """Every trainer.* key is an argument of lightning.Trainer with a value of its type; max_steps >= 1."""
    import lightning as L

    signature = inspect.signature(L.Trainer.__init__)
    hints = typing.get_type_hints(L.Trainer.__init__)
    known = [n for n in signature.parameters if n != "self"]
    for key, value in node.items():
        if key.startswith("_"):
            continue
        if key not in known:
            hint = difflib.get_close_matches(key, known, n=1)
            raise ConfigError(
                f"trainer.{key}: not an argument of lightning.Trainer"
                + (f" (did you mean {hint[0]!r}?)" if hint else "")
            )
        _check_primitive(f"trainer.{key}", value, _omegaconf_type(hints.get(key, Any)))
    steps = node.get("max_steps", -1)
    if not isinstance(steps, int) or isinstance(steps, bool) or steps < 1:
        raise ConfigError(f"trainer.max_steps={steps!r}: expected an int >= 1 (training is counted in steps)")


def _check_primitive(key: str, value: Any, hint: Any) -> None:
    if hint is Any or (value is None and typing.get_origin(hint) in (typing.Union, types.UnionType)):
        return
    inner = next((a for a in typing.get_args(hint) if a is not type(None)), hint)
    ok = isinstance(value, inner) and not (inner is int and isinstance(value, bool))
    if inner is float and isinstance(value, int) and not isinstance(value, bool):
        ok = True
    if not ok:
        raise ConfigError(f"{key}={value!r}: expected {type_name(hint)}")


def check_train_config(cfg: DictConfig) -> dict:
    """Every node typed and checked; returns the plain-data model spec and optim config (dicts)."""
    from tau.models.base import model_config, model_spec
    from tau.optim import OptimConfig
    from tau.ssl import SSLConfig

    build_config(SSLConfig, cfg.ssl, "ssl")
    optim = build_config(OptimConfig, cfg.optim, "optim")
    cls, config = model_config(OmegaConf.to_container(cfg.model, resolve=True))
    check_trainer(OmegaConf.to_container(cfg.trainer, resolve=True))
    check_data_config(cfg.data)
    return {"model": model_spec(cls, config), "optim": dataclasses.asdict(optim)}


def check_data_config(node: DictConfig) -> None:
    """The data node against `datamodules.datamodule.TacAuraDataConfig` (what the DataModule takes)."""
    from datamodules.datamodule import TacAuraDataConfig

    values = OmegaConf.to_container(node, resolve=True)
    fields = {f.name for f in dataclasses.fields(TacAuraDataConfig)}
    build_config(TacAuraDataConfig, {k: v for k, v in values.items() if k in fields}, "data")
