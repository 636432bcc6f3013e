"""The analysis model of ladder rung 3 (model=privileged) and `backbone.init` from a τ inference checkpoint."""

import pytest
import torch

from tau.conf import build_config
from tau.model import TauConfig, TauModel
from tau.models.base import build_model, model_spec
from tau.models.checkpoint import save_inference_checkpoint
from tau.models.pi05 import Pi05, Pi05ModelConfig
from tau.models.privileged import PrivilegedConfig, PrivilegedPolicy
from tau.testing import make_batch


def _privileged(seed=0) -> PrivilegedPolicy:
    torch.manual_seed(seed)
    return PrivilegedPolicy(build_config(PrivilegedConfig, {}, "model"))


def _batch(b=2):
    batch = make_batch(b=b)
    batch["privileged"] = torch.randn(b, 26, generator=torch.Generator().manual_seed(1))
    return batch


def test_privileged_model_reads_the_object_state_and_no_image():
    model = _privileged()
    assert model.cameras == () and "privileged" in model.batch_keys and "images" not in model.batch_keys
    batch = _batch()
    opt = torch.optim.SGD(model.parameters(), lr=0.05)
    for _ in range(3):  # a few steps, so that the zero-initialized output layers pass the prefix on
        opt.zero_grad()
        model.compute_loss(batch)["total"].backward()
        opt.step()
    noise = torch.randn(2, 10, 32, generator=torch.Generator().manual_seed(2))
    out = model.predict_action(batch, noise=noise, num_steps=2)
    assert out.shape == (2, 10, 8)
    other_images = {**batch, "images": {c: -v for c, v in batch["images"].items()}}
    assert torch.equal(model.predict_action(other_images, noise=noise, num_steps=2), out)  # images unread
    other_state = {**batch, "privileged": batch["privileged"] + 1.0}
    assert not torch.allclose(model.predict_action(other_state, noise=noise, num_steps=2), out)
    loss = model.compute_loss(batch)["total"]
    loss.backward()
    assert torch.isfinite(loss) and model.privileged_proj[0].weight.grad.abs().sum() > 0


def test_privileged_model_names_a_missing_or_wrong_state():
    model = _privileged()
    batch = _batch()
    batch["privileged"] = batch["privileged"][:, :5]
    with pytest.raises(ValueError, match=r"batch\['privileged'\] must be \(B, 26\)"):
        model.compute_loss(batch)
    with pytest.raises(ValueError, match="reads no image"):
        PrivilegedConfig(cameras=["front"])


def test_the_training_memory_estimate_skips_a_model_without_images():
    """train.py prints the estimate before training; the trace needs an image, the privileged model reads none."""
    from tau.train import training_memory_estimate

    assert training_memory_estimate(_privileged(), batch_size=8) is None
    tau = TauModel(build_config(TauConfig, {}, "model"))
    assert training_memory_estimate(tau, batch_size=2) is not None


def test_zscore_input_norm_uses_the_data_statistics_and_travels_in_the_weights(tmp_path):
    """input_norm=zscore: (x - mean) / std with the set's observation.privileged statistics, refused unset or
    malformed; the statistics are buffers, so an inference checkpoint carries them."""
    from tau.models.checkpoint import load_inference_checkpoint

    torch.manual_seed(0)
    model = PrivilegedPolicy(build_config(PrivilegedConfig, {"input_norm": "zscore"}, "model"))
    batch = _batch()
    with pytest.raises(RuntimeError, match="not set"):
        model.compute_loss(batch)
    with pytest.raises(ValueError, match=r"input_norm=zscore needs .* shape \(26,\)"):
        model.set_data_stats({"privileged": {"mean": [0.0] * 5, "std": [1.0] * 5}})
    with pytest.raises(ValueError, match="must be >= 0"):
        model.set_data_stats({"privileged": {"mean": [0.0] * 26, "std": [1.0] * 25 + [-1.0]}})
    mean, std = torch.linspace(-1, 1, 26), torch.linspace(0.1, 2.0, 26)
    model.set_data_stats({"privileged": {"mean": mean.tolist(), "std": std.tolist()}})
    torch.testing.assert_close(model.normalize_privileged(batch["privileged"]), (batch["privileged"] - mean) / std)
    assert torch.isfinite(model.compute_loss(batch)["total"])
    loaded, _ = load_inference_checkpoint(save_inference_checkpoint(tmp_path / "z", model))
    torch.testing.assert_close(loaded.privileged_std, std)
    log1p = _privileged()
    x = torch.tensor([[-2.0, 0.0, 3.0] + [0.0] * 23])
    torch.testing.assert_close(
        log1p.normalize_privileged(x)[0, :3], torch.tensor([-1.0986, 0.0, 1.3863]), atol=1e-4, rtol=0
    )
    assert not hasattr(log1p, "privileged_mean")  # log1p checkpoints keep their key set
    with pytest.raises(ValueError, match="input_norm='minmax'"):
        PrivilegedConfig(input_norm="minmax")


def test_privileged_model_round_trips_its_spec():
    model = _privileged()
    rebuilt = build_model(model_spec(model), training=False)
    assert isinstance(rebuilt, PrivilegedPolicy) and rebuilt.config == model.config


def _pi05_base(tmp_path, seed=3, **backbone):
    torch.manual_seed(seed)
    cfg = build_config(Pi05ModelConfig, {"backbone": backbone} if backbone else {}, "model")
    base = Pi05(cfg)
    return base, save_inference_checkpoint(tmp_path / "base", base)


def test_tau_starts_from_a_pi05_base_with_e_tou_and_the_ssl_targets_from_its_vision_tower(tmp_path):
    """The study's fine-tune: `backbone.init=<base>/checkpoints/last` (τ layout) through the one loader."""
    base, path = _pi05_base(tmp_path)
    torch.manual_seed(0)
    fresh = TauModel(build_config(TauConfig, {}, "model"))
    torch.manual_seed(0)
    tau = TauModel(build_config(TauConfig, {"backbone": {"init": str(path)}}, "model"))
    for k, v in base.backbone.state_dict().items():
        assert torch.equal(tau.backbone.state_dict()[k], v), k
    tower = base.backbone.vision_tower.state_dict()
    for copy in (tau.tactile.touch_encoder.tower, tau.ssl.target_encoder):
        for k, v in copy.state_dict().items():
            assert torch.equal(v, tower[k]), k
    own = {k: v for k, v in fresh.tactile.state_dict().items() if "touch_encoder" not in k}
    assert own and all(torch.equal(tau.tactile.state_dict()[k], v) for k, v in own.items())  # τ's adapter: fresh


def test_a_base_of_another_size_is_refused_before_loading(tmp_path):
    _, path = _pi05_base(tmp_path, image_size=32)
    with pytest.raises(ValueError, match=r"image_size: config 64, checkpoint 32"):
        TauModel(build_config(TauConfig, {"backbone": {"init": str(path)}}, "model"))


def test_every_table1_row_builds_its_model_from_its_own_base_at_toy_scale(tmp_path):
    """What `python -m tau.experiments table1 scale=toy` trains, built: the scale's and the row's overrides and
    `backbone.init=<the row's base>`, each base saved from its own row of the base study (π0: a π0 base)."""
    from tau.conf import check_train_config
    from tau.experiments.runner import RunConfig, base_row, train_overrides
    from tau.experiments.studies import BASE, TABLE1
    from tests.framework.conftest import compose_train

    run = RunConfig(scale="toy")

    def spec(study, row, base=None):
        return check_train_config(compose_train(train_overrides(run, study, row, base), tmp_path))["model"]

    bases = {}
    for name in dict.fromkeys(r.base for r in TABLE1.rows):
        torch.manual_seed(0)
        base = build_model(spec(BASE, base_row(name)))
        bases[name] = (base, str(save_inference_checkpoint(tmp_path / name, base)))
    for row in TABLE1.rows:
        base, path = bases[row.base]
        model = build_model(spec(TABLE1, row, path))
        backbone = getattr(model, "backbone", None)
        if backbone is None:  # ForceFlow†: no VLA backbone to start from
            continue
        assert backbone.config.arch == base.backbone.config.arch, row.name
        weights = base.backbone.state_dict()
        for k, v in backbone.state_dict().items():
            assert torch.equal(v, weights[k]), (row.name, k)


def test_every_ladder_row_composes_and_builds_its_model(tmp_path):
    """What `python -m tau.experiments ladder` trains at the CPU scale: each row's overrides compose into a
    valid train config and its model builds (a misspelled field or a switch of another model fails here)."""
    from tau.conf import check_train_config
    from tau.experiments.runner import RunConfig, train_overrides
    from tau.experiments.studies import LADDER
    from tests.framework.conftest import compose_train

    run = RunConfig(scale="cpu")
    for row in LADDER.rows:
        cfg = check_train_config(compose_train(train_overrides(run, LADDER, row, None), tmp_path))
        model = build_model(cfg["model"], training=False)
        for override in row.overrides:
            key, value = override.split("=", 1)
            if key.startswith("model.") and "." not in key[len("model.") :]:
                actual = getattr(model.config, key[len("model.") :])
                shown = f"[{','.join(map(str, actual))}]" if isinstance(actual, list) else str(actual)  # Hydra's list
                assert shown == value, (row.name, override)
