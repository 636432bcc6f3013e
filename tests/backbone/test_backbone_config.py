"""Sizes, validation, the reference parameter counts (meta device) and the state_dict key layout."""

import re

import pytest
import torch
from backbone_testing import make_obs
from safetensors.torch import load_file, save_file

from tau.backbone import SIZES, GemmaSpec, Pi05Config, Pi05Model

# Reference sizes (openpi `src/openpi/models/gemma.py` variants and PaliGemma's SigLIP), derived from the published shapes:
# SigLIP So400m/14 at 224 px without head = 412,442,352 (the published So400m vision count);
# Gemma 2B with the PaliGemma vocabulary 257152 (2,506,172,416 with Gemma's own 256000 vocab);
# Gemma 300M expert with adaRMSNorm (each norm is Linear(1024, 3072) instead of a weight).
PI05_COUNTS = {
    "vision_tower": 412_442_352,
    "multi_modal_projector": 1152 * 2048 + 2048,
    "language_model": 2_506_172_416 + (257_152 - 256_000) * 2048,
    "gemma_expert": 18 * (1024 * 2048 * 2 + 1024 * 256 * 2 + 3 * 1024 * 4096 + 2 * (1024 * 3072 + 3072))
    + (1024 * 3072 + 3072),
    "action_time_heads": (32 * 1024 + 1024) + (1024 * 32 + 32) + 2 * (1024 * 1024 + 1024),
}

KEY_FAMILIES = [
    r"paligemma_with_expert\.paligemma\.model\.vision_tower\.vision_model\."
    r"(embeddings\.(patch_embedding|position_embedding)|post_layernorm|"
    r"encoder\.layers\.\d+\.(layer_norm1|layer_norm2|mlp\.fc1|mlp\.fc2|self_attn\.(q|k|v|out)_proj))\.(weight|bias)",
    r"paligemma_with_expert\.paligemma\.model\.multi_modal_projector\.linear\.(weight|bias)",
    r"paligemma_with_expert\.paligemma\.model\.language_model\.(embed_tokens\.weight|norm\.weight|"
    r"layers\.\d+\.(self_attn\.(q|k|v|o)_proj|mlp\.(gate|up|down)_proj|input_layernorm|post_attention_layernorm)"
    r"\.weight)",
    r"paligemma_with_expert\.gemma_expert\.model\.(norm\.dense\.(weight|bias)|layers\.\d+\."
    r"(self_attn\.(q|k|v|o)_proj\.weight|mlp\.(gate|up|down)_proj\.weight|"
    r"(input_layernorm|post_attention_layernorm)\.dense\.(weight|bias)))",
    r"(action_in_proj|action_out_proj|time_mlp_in|time_mlp_out)\.(weight|bias)",
    r"state_proj\.(weight|bias)",  # π0's name; only with state_encoding="continuous" (tiny/small)
]


def _unmatched(keys):
    return [k for k in keys if not any(re.fullmatch(f, k) for f in KEY_FAMILIES)]


@pytest.fixture(scope="module")
def meta_pi05():
    with torch.device("meta"):
        return Pi05Model(Pi05Config.from_size("pi05"))


def test_pi05_meta_parameter_counts_match_reference(meta_pi05):
    counts = meta_pi05.parameter_counts()
    assert {k: counts[k] for k in PI05_COUNTS} == PI05_COUNTS
    assert counts["total"] == sum(PI05_COUNTS.values())
    assert all(p.is_meta for p in meta_pi05.parameters())


def test_pi05_keys_follow_reference_layout(meta_pi05):
    keys = list(meta_pi05.state_dict())
    assert _unmatched(keys) == []
    assert "paligemma_with_expert.paligemma.model.vision_tower.vision_model.encoder.layers.26.mlp.fc2.bias" in keys
    assert "paligemma_with_expert.gemma_expert.model.layers.17.post_attention_layernorm.dense.weight" in keys
    assert not any("gemma_expert.model.embed_tokens" in k for k in keys)  # the expert has no embedding
    assert not any(k.startswith("paligemma_with_expert.gemma_expert") and k.endswith("layernorm.weight") for k in keys)


@pytest.mark.parametrize("size", ["tiny", "cpu", "small"])
def test_sizes_build_with_expected_scale(size):
    cfg = Pi05Config.from_size(size)
    with torch.device("meta"):
        model = Pi05Model(cfg)
    total = model.parameter_counts()["total"]
    low, high = {"tiny": (1e6, 3e6), "cpu": (3e6, 10e6), "small": (20e6, 60e6)}[size]
    assert low <= total <= high
    assert _unmatched(model.state_dict()) == []
    assert model.vlm_width == cfg.vlm.width and model.vision_width == cfg.vision.width


def test_tiny_keys_and_shapes(tiny_model):
    sd = tiny_model.state_dict()
    assert _unmatched(sd) == []
    cfg = tiny_model.config
    assert sd["action_in_proj.weight"].shape == (cfg.expert.width, 32)
    assert sd["paligemma_with_expert.paligemma.model.language_model.embed_tokens.weight"].shape == (259, cfg.vlm.width)


def test_unknown_size_suggests_closest():
    with pytest.raises(ValueError, match="did you mean 'tiny'"):
        Pi05Config.from_size("tinny")


def test_unknown_override_names_field():
    with pytest.raises(ValueError, match="action_horizn"):
        Pi05Config.from_size("tiny", action_horizn=5)


@pytest.mark.parametrize(
    "override, needle",
    [
        ({"attn_implementation": "flash"}, "attn_implementation='flash'"),
        ({"action_dim": 40}, "action_dim=40"),
        ({"image_size": 70}, "image_size=70"),
        ({"expert": GemmaSpec(width=64, depth=3, mlp_dim=256, num_heads=2, num_kv_heads=1, head_dim=32)}, "num_heads"),
        ({"max_token_len": 0}, "max_token_len"),
    ],
)
def test_invalid_config_raises_naming_value(override, needle):
    with pytest.raises(ValueError, match=re.escape(needle)):
        Pi05Config.from_size("tiny", **override)


def test_pi05_tokenizer_without_file_names_what_is_missing(meta_pi05):
    with pytest.raises(ValueError, match="tokenizer_path"):
        _ = meta_pi05.tokenizer


def test_reference_size_numbers():
    cfg = SIZES["pi05"]
    assert (
        cfg.vlm.width,
        cfg.vlm.depth,
        cfg.vlm.mlp_dim,
        cfg.vlm.num_heads,
        cfg.vlm.num_kv_heads,
        cfg.vlm.head_dim,
    ) == (2048, 18, 16384, 8, 1, 256)
    assert (cfg.expert.width, cfg.expert.mlp_dim) == (1024, 4096)
    assert cfg.num_image_tokens == 256 and cfg.vocab_size == 257152 and cfg.max_token_len == 200


def test_safetensors_round_trip_is_exact(tiny_model, tmp_path):
    save_file(tiny_model.state_dict(), tmp_path / "model.safetensors")
    restored = Pi05Model(tiny_model.config).eval()
    missing, unexpected = restored.load_state_dict(load_file(tmp_path / "model.safetensors"), strict=True)
    assert not missing and not unexpected
    obs = make_obs(tiny_model, 2)
    noise = torch.randn(2, tiny_model.config.action_horizon, 32)
    assert torch.equal(restored.sample_actions(obs, noise=noise), tiny_model.sample_actions(obs, noise=noise))
