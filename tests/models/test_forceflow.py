"""ForceFlow†: the DiT policy's flow loss, min-max mapping, summary targets, history switches."""

import pytest
import timm
import torch
from safetensors.torch import save_file

from datamodules.stats import Normalizer
from tau.backbone import SIZES
from tau.models.forceflow import ForceFlowConfig
from tau.models.forcevla.pseudo_wrench import WRENCH_DIM, pseudo_wrench
from tests.models.conftest import MINMAX, STATS, build, count, noise_time

SUMMARY_DIM = 2 * WRENCH_DIM  # the pseudo-wrench of both sensors (12)


def test_loss_decreases_on_a_fixed_batch_and_sampling_shapes(batch):
    model = build("forceflow")
    noise, time = noise_time(model)
    assert noise.shape == (2, 10, 8 + SUMMARY_DIM)
    opt = torch.optim.Adam(model.parameters(), lr=2e-3)
    losses = []
    for _ in range(12):
        out = model.compute_loss(batch, noise=noise, time=time)
        opt.zero_grad()
        out["total"].backward()
        opt.step()
        losses.append(out["total"].item())
    assert losses[-1] < 0.5 * losses[0], losses
    assert torch.equal(out["total"], out["il"]) and {"flow/actions", "flow/summary", "summary/x0_mse"} <= set(out)
    model.eval()
    sample = model.sample(batch, noise=noise)
    assert sample["actions"].shape == (2, 10, 8) and sample["summary"].shape == (2, 10, SUMMARY_DIM)
    torch.testing.assert_close(model.predict_action(batch, noise=noise), sample["actions"])
    unsupervised = [h for h in range(10) if h not in (2, 5, 8)]  # offsets 3, 6, 9 -> tokens 2, 5, 8
    assert sample["summary"][:, unsupervised].abs().max() < 1e-6  # held on x_t = t * noise, 0 at t = 0
    assert sample["summary"][:, [2, 5, 8]].abs().min() > 0


def test_min_max_mapping_of_the_quantile_normalized_values():
    model = build("forceflow")
    norm = Normalizer.from_dict(STATS["norm_stats"])
    lo, hi = torch.tensor(MINMAX["min"]), torch.tensor(MINMAX["max"])
    for raw, expected in ((lo, -1.0), (hi, 1.0), ((lo + hi) / 2, 0.0)):
        x_q = norm.normalize("action", raw)
        torch.testing.assert_close(model._to_model(x_q, "action"), torch.full((8,), expected), atol=1e-5, rtol=0)
    x = torch.randn(4, 8)
    torch.testing.assert_close(model._to_processor(model._to_model(x, "action")), x)


def test_missing_statistics_are_an_error_and_the_quantile_switch_needs_none(batch):
    torch.manual_seed(0)
    from tau.models.forceflow import ForceFlowModel

    model = ForceFlowModel(ForceFlowConfig())
    with pytest.raises(RuntimeError, match="set_data_stats"):
        model.compute_loss(batch)
    with pytest.raises(ValueError, match="minmax"):
        model.set_data_stats({k: v for k, v in STATS.items() if k != "minmax"})
    short = {**STATS, "minmax": {k: {"min": [0.0] * 7, "max": [1.0] * 7} for k in STATS["minmax"]}}
    with pytest.raises(ValueError, match="8 dims"):
        model.set_data_stats(short)
    quantile = ForceFlowModel(ForceFlowConfig(normalization="quantile"))
    quantile.set_data_stats({})  # nothing needed
    assert torch.isfinite(quantile.compute_loss(batch)["total"])


def test_summary_targets_sit_at_the_offsets_and_respect_future_padding(batch):
    model = build("forceflow")
    x, mask = model.targets(batch)
    wrench = pseudo_wrench(batch["future_tactile"]).flatten(2)  # (B, K, 12)
    torch.testing.assert_close(x[:, [2, 5, 8], 8:], wrench)
    assert mask[:, [2, 5, 8], 8:].all() and not mask[:, [0, 1, 3, 4, 6, 7, 9], 8:].any()
    padded = dict(batch, future_is_pad=torch.tensor([[False, False, True], [False, False, False]]))
    _, mask2 = model.targets(padded)
    assert not mask2[0, 8, 8:].any() and mask2[1, 8, 8:].all()


def _open_zero_init(model):
    """adaLN-Zero and the zero final layer make an untrained DiT ignore its inputs: give them random weights."""
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        for name, p in model.named_parameters():
            if "adaLN_modulation" in name or "final_layer.linear" in name:
                p.copy_(torch.randn(p.shape, generator=gen) * 0.1)
    return model


def test_future_tactile_trains_the_summary_but_never_reaches_the_actions(batch):
    model = _open_zero_init(build("forceflow")).eval()
    noise, time = noise_time(model)
    other = dict(batch, future_tactile=torch.rand_like(batch["future_tactile"]))
    assert not torch.equal(model.compute_loss(batch, noise, time)["il"], model.compute_loss(other, noise, time)["il"])
    assert torch.equal(model.predict_action(batch, noise=noise), model.predict_action(other, noise=noise))
    current = dict(batch, tactile=torch.rand_like(batch["tactile"]))  # the condition does see the current touch
    assert not torch.equal(model.predict_action(batch, noise=noise), model.predict_action(current, noise=noise))


def test_predict_summary_switch_removes_the_summary_dims(batch):
    full, actions_only = build("forceflow"), build("forceflow", predict_summary=False)
    w = full.config.d_model
    assert count(full) - count(actions_only) == SUMMARY_DIM * w + SUMMARY_DIM * (w + 1)  # x_proj in, final out
    out = actions_only.compute_loss(dict(batch, future_tactile=None))  # future tactile is not read
    assert "flow/summary" not in out and actions_only.noise_shape(2) == (2, 10, 8)


def test_history_switches_read_the_history_keys(batch):
    hist = build("forceflow", tactile_history=10, obs_frames=2)
    with pytest.raises(KeyError):
        hist.compute_loss(batch)
    b = 2
    extra = {
        "tactile_history": torch.rand(b, 10, 2, 3, 64, 64),
        "image_history": {c: torch.rand(b, 2, 3, 64, 64) * 2 - 1 for c in ("wrist", "front")},
        "state_history": torch.rand(b, 2, 8) * 2 - 1,
    }
    assert torch.isfinite(hist.compute_loss({**batch, **extra})["total"])
    assert hist.tactile_mlp[0].in_features == 10 * SUMMARY_DIM and hist.context_pos.shape[1] == 4
    assert {"tactile_history", "image_history", "state_history"} <= set(hist.batch_keys)
    with pytest.raises(ValueError, match="10 steps"):
        hist.compute_loss({**batch, **extra, "tactile_history": torch.rand(b, 3, 2, 3, 64, 64)})


def test_paper_size_and_local_image_weights(tmp_path):
    paper = ForceFlowConfig(backbone=SIZES["pi05"])
    assert (paper.d_model, paper.num_heads, paper.depth) == (384, 6, 12)
    torch.manual_seed(3)
    ref = timm.create_model("resnet18", pretrained=False, num_classes=0)
    save_file({k: v.contiguous() for k, v in ref.state_dict().items()}, str(tmp_path / "r18.safetensors"))
    model = build("forceflow", image_weights=str(tmp_path / "r18.safetensors"))
    for enc in model.image_encoders:
        for k, v in ref.state_dict().items():
            assert torch.equal(enc.trunk.state_dict()[k], v), k
    with pytest.raises(FileNotFoundError, match="safetensors"):
        build("forceflow", image_weights=str(tmp_path / "missing.pth"))
