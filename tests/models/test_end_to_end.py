"""Every baseline through the real entry points: `train.py model=<name>` (Hydra config, DataModule,
Lightning, checkpoints), the inference checkpoint as a policy, and one closed-loop trial of `eval.py`."""

import math

import pytest
import torch

from tau.experiments.studies import PI0_BACKBONE
from tau.policy import load_policy
from tau.sim.evaluate import EvalConfig, evaluate
from tau.train import train
from tests.framework.conftest import compose_train

FEW_STEPS = [
    "trainer.max_steps=2",
    "trainer.val_check_interval=2",
    "trainer.limit_val_batches=1",
    "trainer.log_every_n_steps=1",
    "callbacks.model_checkpoint.every_n_train_steps=2",
    "test_after_fit=false",
]
EXTRA = {
    "forcevla": ["router/dropped_frac", "router/entropy"],
    "forceflow": ["train/flow/summary"],
    "trex": ["train/tactile_flow"],
    "pi0": [],
}
# π0 at the tiny size: π0's architecture (tau.experiments.studies.PI0_BACKBONE)
ARCH = {"pi0": list(PI0_BACKBONE)}


@pytest.mark.parametrize("name", ["forcevla", "forceflow", "trex", "pi0"])
def test_train_save_load_and_evaluate(name, tmp_path, tiny_root):
    overrides = [f"model={name}", *ARCH.get(name, []), *FEW_STEPS]
    metrics, objects = train(compose_train(overrides, tmp_path, tiny_root))
    model = objects["model"].model
    assert type(model).name == name and objects["trainer"].global_step == 2
    for key in ["train/il", "val/action_mse", *EXTRA[name]]:
        assert math.isfinite(metrics[key]), key
    last = tmp_path / "checkpoints" / "last"
    policy = load_policy(last)
    assert type(policy.model) is type(model)
    trained = model.inference_state_dict()
    for k, v in policy.model.state_dict().items():
        assert torch.equal(v, trained[k]), k
    result = evaluate(
        EvalConfig(
            policy="ckpt",
            ckpt=str(last),
            tasks="stamp_press",
            trials=1,
            workers=0,
            videos=0,
            max_steps=6,
            out=str(tmp_path / "eval"),
        )
    )
    (trial,) = result["trials"]
    assert trial["steps"] == 6 and len(trial["stages"]) == 3


def test_a_wrong_baseline_field_is_an_error_before_any_data_work(tmp_path):
    from hydra.errors import ConfigCompositionException

    from tau.conf import ConfigError

    with pytest.raises(ConfigError, match=r"forcevla.fused_select='last': expected one of"):
        train(compose_train(["model=forcevla", "model.fused_select=last", *FEW_STEPS], tmp_path))
    with pytest.raises(ConfigCompositionException, match="cascade_splt"):  # the schema knows every field
        compose_train(["model=trex", "model.cascade_splt=0.5"], tmp_path)
    assert not (tmp_path / "checkpoints").exists()
