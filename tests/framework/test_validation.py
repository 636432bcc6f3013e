"""Every config node has a schema: a wrong type or value fails at composition or before any data work, naming the key."""

import re
import time
from dataclasses import asdict, fields
from pathlib import Path

import pytest
import yaml
from hydra.errors import ConfigCompositionException, MissingConfigException

from tau.conf import ConfigError, check_train_config
from tau.ssl import SSLConfig
from tau.train import train
from tests.framework.conftest import CONF_DIR, compose_train

# A data root that does not exist and no generator: reaching the data would raise a different error.
NO_DATA = ["data.root=/nonexistent/tau-data", "data.generator=null"]


def _cause_chain(e: BaseException) -> str:
    out = []
    while e is not None:
        out.append(str(e))
        e = e.__cause__ or e.__context__
    return "\n".join(out)


@pytest.mark.parametrize(
    "override,match",
    [
        ("ssl.enabled=flase", r"Key 'enabled' not in 'SSLConfig'"),  # the switch is `ablation` (one per decision)
        ("ssl.offsets=abc", r"ssl\.offsets"),
        ("ssl.offsets=3", r"ssl\.offsets"),
        ("ssl.offsets=[3.5,6]", r"'3\.5'.*could not be converted to Integer"),
        ("ssl.weight=0.3x", r"'0\.3x'.*could not be converted to Float"),
        ("backbone.image_size=abc", r"backbone\.image_size"),
        ("optim.lr=fast", r"optim\.lr"),
        ("seed=zero", r"seed"),
        ("model.tactile.token_pooling=[1]", r"token_pooling"),
    ],
)
def test_wrong_types_fail_at_composition(override, match, tmp_path):
    with pytest.raises(ConfigCompositionException) as err:
        compose_train([override], tmp_path)
    assert re.search(match, _cause_chain(err.value)), _cause_chain(err.value)


@pytest.mark.parametrize(
    "override,match",
    [
        ("data.augment=flase", r"data\.augment='flase': expected bool"),
        ("data.batch_size=eight", r"data\.batch_size='eight': expected int"),
        ("data.val_fraction=1.5", r"val_fraction=1\.5"),
        ("trainer.max_steps=-1", r"trainer\.max_steps=-1: expected an int >= 1"),
        ("trainer.max_steps=0", r"trainer\.max_steps=0: expected an int >= 1"),
        ("trainer.max_steps=many", r"trainer\.max_steps='many': expected int"),
        (
            "+trainer.max_step=5",
            r"trainer\.max_step: not an argument of lightning\.Trainer \(did you mean 'max_steps'\?\)",
        ),
        ("ssl.predict=both", r"ssl\.predict='both': expected one of \('delta', 'absolute'\)"),
        ("ssl.offsets=[0,3]", r"ssl\.offsets=\[0, 3\]: expected distinct integers >= 1"),
        ("ssl.offsets=[3,12]", r"inside the action horizon"),
        ("optim.lr=-1.0", r"optim\.lr=-1\.0: expected a finite value > 0"),
        ("model.ablation=no_sssl", r"ablation='no_sssl': expected one of"),
        ("+model.tactile.pooling=mean", r"model\.tactile\.pooling: unknown key \(did you mean 'token_pooling'\?\)"),
        ("model._target_=tau.model.TauConfig", r"is not a tau\.models\.BaseModel subclass"),
    ],
)
def test_wrong_values_fail_before_any_data_work(override, match, tmp_path):
    cfg = compose_train([override, *NO_DATA], tmp_path)
    t0 = time.perf_counter()
    with pytest.raises((ConfigError, ValueError)) as err:
        train(cfg)
    assert err.match(match), str(err.value)
    assert "nonexistent/tau-data" not in _cause_chain(err.value)  # failed before the data
    assert time.perf_counter() - t0 < 5.0


def test_a_typo_in_ablation_fails_at_once(tmp_path):
    t0 = time.perf_counter()
    with pytest.raises(MissingConfigException, match="ablation/no_sssl"):
        compose_train(["ablation=no_sssl"], tmp_path)
    assert time.perf_counter() - t0 < 5.0


def test_a_contradictory_model_choice_is_an_error(tmp_path):
    with pytest.raises(ConfigError, match=r"ablation=no_tactile is π0\.5 \(model=pi05\), but model=tau"):
        train(compose_train(["ablation=no_tactile", "model=tau", *NO_DATA], tmp_path))
    with pytest.raises(ConfigCompositionException, match=r"Key 'ablation' not in 'Pi05ModelConfig'"):
        compose_train(["model=pi05", "ablation=no_ssl"], tmp_path)


def test_a_required_value_is_named(tmp_path):
    cfg = compose_train(["data.root=???"], tmp_path)
    with pytest.raises(ConfigError, match=r"data\.root: a value is required"):
        train(cfg)


def test_booleans_accept_only_booleans(tmp_path):
    cfg = compose_train(["data.augment=false", "train=false"], tmp_path)
    assert cfg.data.augment is False
    with pytest.raises(ConfigCompositionException, match="train"):
        compose_train(["train=flase"], tmp_path)


# ------------------------------------------------------------------------------------ one source per number
def test_ssl_defaults_come_from_the_dataclass_only(tmp_path):
    cfg = compose_train([], tmp_path)
    assert dict(cfg.ssl) == asdict(SSLConfig())
    assert yaml.safe_load((CONF_DIR / "train.yaml").read_text())["ssl"] == {}


def test_backbone_yamls_hold_only_the_size_and_true_overrides():
    for path in sorted((CONF_DIR / "backbone").glob("*.yaml")):
        node = yaml.safe_load(path.read_text())
        assert node["defaults"][0] == f"/backbone_size/{path.stem}@_here_", path
        extra = set(node) - {"defaults"}
        assert extra == ({"gradient_checkpointing"} if path.stem in ("pi05", "pi0") else set()), (path, extra)


def test_optim_defaults_come_from_the_dataclass(tmp_path):
    from tau.optim import OptimConfig

    cfg = compose_train(["optim=paper"], tmp_path)
    assert dict(cfg.optim) == asdict(OptimConfig())
    assert check_train_config(compose_train(["optim=paper", "trainer=gpu"], tmp_path))["optim"]["decay_steps"] is None


def test_eval_schema_has_every_evaluator_field():
    from tau.conf import eval_schema
    from tau.sim.evaluate import EvalConfig

    schema = {f.name: f for f in fields(eval_schema())}
    for f in fields(EvalConfig):
        assert f.name in schema and schema[f.name].default == f.default, f.name


def test_conf_dir_is_the_repo_conf():
    assert Path(CONF_DIR, "train.yaml").is_file() and Path(CONF_DIR, "eval.yaml").is_file()


def test_eval_composes_like_train_and_writes_into_its_run_directory(tmp_path):
    import json

    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from omegaconf import open_dict

    from tau.conf import register_resolvers, register_schemas
    from tau.eval import eval_config, run_eval

    register_resolvers()
    register_schemas()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        overrides = ["policy=zero", "tasks=[stamp_press]", "trials=1", "workers=0", "videos=0", "max_steps=3"]
        cfg = compose("eval", overrides=[*overrides, "image_size=32"])
        with pytest.raises(ConfigCompositionException, match="trials=many"):
            compose("eval", overrides=["trials=many"])
    with open_dict(cfg):
        cfg.paths.output_dir = str(tmp_path)
    assert eval_config(cfg).tasks == "stamp_press"  # a list on the command line is the comma list
    result = run_eval(cfg)
    assert result["name"] == "zero" and json.loads((tmp_path / "results.json").read_text())["avg"] == 0.0
