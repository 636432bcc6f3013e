"""Strict loading of openpi- and LeRobot-layout files: tying, named errors, sizes from shapes, precision, meta build."""

import json

import pytest
import torch
from ckpt_testing import LOAD_ARGS, TINY_VISION, norm_stats, outputs, tiny_model, write_lerobot, write_openpi
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from tau.checkpoints import (
    LayoutError,
    MissingKeysError,
    ShapeMismatchError,
    TiedEmbeddingError,
    UnexpectedKeysError,
    load_model,
    load_weights,
    read_checkpoint,
)
from tau.checkpoints import load as load_module
from tau.checkpoints.keys import EMBED, EXPERT_LM_HEAD, LM_HEAD


def _keys(directory):
    with safe_open(str(directory / "model.safetensors"), framework="pt") as f:
        return set(f.keys())


def _rewrite(directory, edit):
    tensors = load_file(directory / "model.safetensors")
    edit(tensors)
    save_file(tensors, directory / "model.safetensors")


def test_openpi_file_has_the_reference_names_and_tying(openpi_dir):
    _, directory = openpi_dir
    keys = _keys(directory)
    assert LM_HEAD in keys and EMBED not in keys  # save_model keeps the tied pair once, as lm_head
    assert EXPERT_LM_HEAD in keys
    assert (
        "paligemma_with_expert.paligemma.model.vision_tower.vision_model.encoder.layers.0.self_attn.q_proj.weight"
        in keys
    )
    assert ("time_mlp_in.weight" in keys) == ("action_time_mlp_in.weight" not in keys)


def test_openpi_layout_loads_strictly_and_reproduces_the_model(openpi_dir, arch):
    source, directory = openpi_dir
    model, report, info = load_model(directory, **LOAD_ARGS)
    assert report.ok and info.layout == "openpi" and info.arch == arch
    assert "tied" in report.embedding and EXPERT_LM_HEAD in report.ignored[0]
    assert info.config.vlm == source.config.vlm and info.config.vision == source.config.vision
    assert info.conventions.action_dim == 8 and info.norm_stats == norm_stats()
    for got, want in zip(outputs(model), outputs(source)):
        assert torch.equal(got, want)


def test_lerobot_layout_loads_strictly_and_reproduces_the_model(lerobot_dir, arch):
    source, directory = lerobot_dir
    assert all(k.startswith("model.") for k in _keys(directory))
    model, report, info = load_model(directory, **LOAD_ARGS)
    assert report.ok and info.layout == "lerobot" and info.arch == arch
    assert info.conventions.pad_state_in_prompt == (arch == "pi05")  # LeRobot pads the state first
    assert info.conventions.normalization == ("mean_std" if arch == "pi0" else "quantile")
    for got, want in zip(outputs(model), outputs(source)):
        assert torch.equal(got, want)


def test_strict_load_builds_on_the_meta_device(openpi_dir, monkeypatch):
    built = []
    original = load_module.build_model

    def spy(config):
        model = original(config)
        built.append(next(model.parameters()).is_meta)
        return model

    monkeypatch.setattr(load_module, "build_model", spy)
    model, _, _ = load_model(openpi_dir[1], **LOAD_ARGS)
    assert built == [True]  # no random initialization of a full model next to the loaded one
    assert not any(p.is_meta for p in model.parameters()) and not any(b.is_meta for b in model.buffers())


def test_openpi_precision_policy(openpi_dir, arch):
    source, directory = openpi_dir
    model, _, _ = load_model(directory, **{**LOAD_ARGS, "precision": "bfloat16"})
    dtypes = {name: p.dtype for name, p in model.named_parameters()}
    vision = "paligemma_with_expert.paligemma.model.vision_tower.vision_model."
    bf16 = [
        vision + "encoder.layers.0.self_attn.q_proj.weight",
        vision + "encoder.layers.0.layer_norm1.weight",
        vision + "post_layernorm.weight",
        "paligemma_with_expert.paligemma.model.multi_modal_projector.linear.weight",
        EMBED,
        "paligemma_with_expert.paligemma.model.language_model.layers.0.mlp.down_proj.weight",
        "paligemma_with_expert.gemma_expert.model.layers.3.self_attn.o_proj.weight",
    ]
    fp32 = [
        vision + "embeddings.patch_embedding.weight",
        vision + "embeddings.position_embedding.weight",
        "paligemma_with_expert.paligemma.model.language_model.layers.0.input_layernorm.weight",
        "paligemma_with_expert.paligemma.model.language_model.norm.weight",
        "action_in_proj.weight",
        "action_out_proj.bias",
    ]
    norm = "dense.weight" if arch == "pi05" else "weight"
    fp32.append(f"paligemma_with_expert.gemma_expert.model.layers.0.post_attention_layernorm.{norm}")
    fp32.append(f"paligemma_with_expert.gemma_expert.model.norm.{norm}")
    assert {k: dtypes[k] for k in bf16} == dict.fromkeys(bf16, torch.bfloat16)
    assert {k: dtypes[k] for k in fp32} == dict.fromkeys(fp32, torch.float32)
    actions, loss = outputs(model)
    ref_actions, _ = outputs(source)
    assert actions.dtype == torch.float32 and torch.isfinite(actions).all() and torch.isfinite(loss).all()
    torch.testing.assert_close(actions, ref_actions, atol=0.15, rtol=0.0)  # bf16 rounding only


def test_load_weights_into_a_built_model(openpi_dir):
    source, directory = openpi_dir
    target = tiny_model(source.config.arch, seed=5)
    assert not torch.equal(outputs(target)[0], outputs(source)[0])
    report, _ = load_weights(target, directory)
    assert report.ok
    for got, want in zip(outputs(target), outputs(source)):
        assert torch.equal(got, want)


# ----------------------------------------------------------------------------- named errors
def test_missing_key_is_a_missing_keys_error(openpi_dir):
    key = "paligemma_with_expert.gemma_expert.model.layers.1.mlp.up_proj.weight"
    _rewrite(openpi_dir[1], lambda t: t.pop(key))
    with pytest.raises(
        MissingKeysError, match=r"missing \(stay randomly initialized\): 1[\s\S]*layers\.1\.mlp\.up_proj"
    ):
        load_model(openpi_dir[1], **LOAD_ARGS)


def test_extra_key_is_an_unexpected_keys_error(openpi_dir):
    _rewrite(openpi_dir[1], lambda t: t.update({"paligemma_with_expert.extra_head.weight": torch.zeros(3)}))
    with pytest.raises(UnexpectedKeysError, match="extra_head"):
        load_model(openpi_dir[1], **LOAD_ARGS)


def test_wrong_shape_is_a_shape_mismatch_error(openpi_dir):
    key = "paligemma_with_expert.paligemma.model.language_model.layers.2.self_attn.k_proj.weight"
    _rewrite(openpi_dir[1], lambda t: t.update({key: torch.zeros(32, 64)}))
    with pytest.raises(ShapeMismatchError, match=r"k_proj\.weight: \(32, 64\) vs \(16, 64\)"):
        load_model(openpi_dir[1], **LOAD_ARGS)


def test_untied_embedding_is_a_tied_embedding_error(openpi_dir):
    _rewrite(openpi_dir[1], lambda t: t.update({EMBED: t[LM_HEAD] + 1.0}))
    with pytest.raises(TiedEmbeddingError, match="UNTIED"):
        load_model(openpi_dir[1], **LOAD_ARGS)


def test_absent_embedding_is_a_tied_embedding_error_not_a_silent_random_one(openpi_dir):
    _rewrite(openpi_dir[1], lambda t: t.pop(LM_HEAD))
    with pytest.raises(TiedEmbeddingError, match="MISSING"):
        load_model(openpi_dir[1], **LOAD_ARGS)


def test_both_names_of_a_tied_pair_load_when_equal(openpi_dir):
    _rewrite(openpi_dir[1], lambda t: t.update({EMBED: t[LM_HEAD].clone()}))
    _, report, _ = load_model(openpi_dir[1], **LOAD_ARGS)
    assert report.ok and "equal" in report.embedding


def test_non_strict_lists_what_stays_random(openpi_dir):
    source, directory = openpi_dir
    key = "paligemma_with_expert.paligemma.model.multi_modal_projector.linear.weight"
    _rewrite(directory, lambda t: t.pop(key))
    with pytest.warns(UserWarning, match=r"stay randomly initialized[\s\S]*multi_modal_projector"):
        model, report, _ = load_model(directory, strict=False, **LOAD_ARGS)
    assert report.missing == [key]
    assert not torch.equal(model.state_dict()[key], source.state_dict()[key])
    assert torch.equal(model.state_dict()[EMBED], source.state_dict()[EMBED])


def test_variant_pair_that_builds_no_model_is_named(openpi_dir):
    config = json.loads((openpi_dir[1] / "config.json").read_text())
    (openpi_dir[1] / "config.json").write_text(json.dumps({**config, "action_expert_variant": "gemma_300m"}))
    with pytest.raises(LayoutError, match=r"'dummy' / 'gemma_300m' give no valid model.*depth"):
        load_model(openpi_dir[1], **LOAD_ARGS)


def test_sizes_that_disagree_with_the_weights_are_a_shape_mismatch(openpi_dir):
    """A size statement (here the sidecar's expert width) is checked against every tensor."""
    expert = {"width": 32, "depth": 4, "mlp_dim": 128, "num_heads": 8, "num_kv_heads": 1, "head_dim": 16}
    (openpi_dir[1] / "tau_checkpoint.json").write_text(json.dumps({"format": "tau.checkpoints/1", "expert": expert}))
    with pytest.raises(
        ShapeMismatchError, match=r"gemma_expert\.model\.layers\.0\.mlp\.gate_proj\.weight: \(128, 64\) vs \(128, 32\)"
    ):
        load_model(openpi_dir[1], **LOAD_ARGS)


def test_unknown_variant_is_named(openpi_dir):
    config = json.loads((openpi_dir[1] / "config.json").read_text())
    (openpi_dir[1] / "config.json").write_text(json.dumps({**config, "paligemma_variant": "gemma_2bb"}))
    with pytest.raises(LayoutError, match="did you mean 'gemma_2b'"):
        read_checkpoint(openpi_dir[1], vision_num_heads=2)


def test_vision_heads_are_asked_for_when_no_shape_states_them(openpi_dir):
    assert TINY_VISION.width != 1152
    with pytest.raises(LayoutError, match="vision_num_heads"):
        read_checkpoint(openpi_dir[1])


def test_layout_is_detected_and_cross_checked(openpi_dir, tmp_path):
    with pytest.raises(LayoutError, match="'openpi'"):
        read_checkpoint(openpi_dir[1], layout="lerobot", vision_num_heads=2)
    config = json.loads((openpi_dir[1] / "config.json").read_text())
    (openpi_dir[1] / "config.json").write_text(json.dumps({**config, "type": "pi05"}))
    with pytest.raises(LayoutError, match="mixes two layouts"):
        read_checkpoint(openpi_dir[1], vision_num_heads=2)


def test_lerobot_type_must_match_the_weights(lerobot_dir, arch):
    directory = lerobot_dir[1]
    config = json.loads((directory / "config.json").read_text())
    other = "pi0" if arch == "pi05" else "pi05"
    (directory / "config.json").write_text(json.dumps({**config, "type": other}))
    with pytest.raises(LayoutError, match=f"says '{other}'"):
        read_checkpoint(directory, vision_num_heads=2)


def test_lerobot_pi05_file_with_pi0_time_mlp_names_is_read_and_reported(tmp_path):
    source = tiny_model("pi05", "lerobot")
    directory = write_lerobot(source, tmp_path / "lr", stats=norm_stats())

    def rename(t):
        for part in ("in", "out"):
            for leaf in ("weight", "bias"):
                t[f"model.action_time_mlp_{part}.{leaf}"] = t.pop(f"model.time_mlp_{part}.{leaf}")

    _rewrite(directory, rename)
    model, report, _ = load_model(directory, **LOAD_ARGS)
    assert report.ok and ("model.action_time_mlp_in.weight", "time_mlp_in.weight") in report.renamed
    assert torch.equal(outputs(model)[0], outputs(source)[0])


def test_bf16_lerobot_file_loads_and_converts_its_dtype(tmp_path):
    source = tiny_model("pi05", "lerobot")
    directory = write_lerobot(source, tmp_path / "lr16", dtype=torch.bfloat16)
    model, report, info = load_model(directory, **LOAD_ARGS)  # float32 requested
    assert report.ok and info.meta.precision == "bfloat16"
    assert all(p.dtype == torch.float32 for p in model.parameters())
    ref = source.state_dict()["action_in_proj.weight"].to(torch.bfloat16).float()
    assert torch.equal(model.state_dict()["action_in_proj.weight"], ref)


def test_missing_weights_file_is_named(tmp_path):
    with pytest.raises(LayoutError, match="model.safetensors"):
        read_checkpoint(tmp_path)


def test_openpi_writer_mimics_a_strict_openpi_load(openpi_dir):
    """openpi's `safetensors.torch.load_model(PI0Pytorch, path)` is strict: every model key but the
    dropped tied name must be in the file; reproduce that check with the heads attached."""
    source, directory = openpi_dir
    file_keys = _keys(directory)
    expected = set(source.state_dict()) - {EMBED} | {LM_HEAD, EXPERT_LM_HEAD}
    assert file_keys == expected
    write_openpi(source, directory.parent / "again")  # the helper leaves the model unchanged
    assert EMBED in source.state_dict() and LM_HEAD not in source.state_dict()
