"""The key table: every tensor of a π0.5 / π0 backbone, its canonical name and its shape.

This table is the contract between the model and every file layout. It is written out here from
the configuration, not read from the modules, so it does not move when a dependency changes its
module nesting (transformers 4.x puts SigLIP one `vision_model.` level deeper than 5.x);
`check_model_keys` fails loudly if the modules ever disagree with it (tested).

Canonical names are openpi's PyTorch names (`PI0Pytorch.state_dict()` under openpi's pinned
transformers; openpi `examples/convert_jax_model_to_pytorch.py` writes them), so the `openpi`
layout is the table with no prefix and LeRobot's is the table under `model.` (`layouts.py`).

Two names exist only in files, never in the model:
- `LM_HEAD` (V, W_vlm): the tied token embedding as openpi and LeRobot store it; the model's
  `EMBED` is filled from it (`safetensors.torch.save_model` drops the other name of a tied pair).
- `EXPERT_LM_HEAD` (V, W_exp): the action expert's language-model head, present and never used
  (the expert has no token embedding and the action loss reads no logits).

Legend: V vocab, W_vis / W_vlm / W_exp widths, M mlp sizes, Hq·D / Hkv·D query / kv channels,
A = max_action_dim, N_pos image positions, p patch size.
"""

from __future__ import annotations

from tau.backbone.cnn import cnn_stages
from tau.backbone.config import GemmaSpec, Pi05Config
from tau.checkpoints.errors import KeyTableError

VISION = "paligemma_with_expert.paligemma.model.vision_tower.vision_model."
PROJECTOR = "paligemma_with_expert.paligemma.model.multi_modal_projector.linear."
LANGUAGE_MODEL = "paligemma_with_expert.paligemma.model.language_model."
EXPERT = "paligemma_with_expert.gemma_expert.model."
EMBED = LANGUAGE_MODEL + "embed_tokens.weight"
LM_HEAD = "paligemma_with_expert.paligemma.lm_head.weight"
EXPERT_LM_HEAD = "paligemma_with_expert.gemma_expert.lm_head.weight"

Shape = tuple[int, ...]

# Parts, in the order `inspect` prints them; `part_of` classifies a canonical name.
PARTS = ("vision_tower", "multi_modal_projector", "language_model", "gemma_expert", "heads", "file_only")


def _vision(config: Pi05Config) -> dict[str, Shape]:
    if config.vision_tower == "cnn":
        return _cnn_vision(config)
    v = config.vision
    w, m, p = v.width, v.mlp_dim, v.patch_size
    keys: dict[str, Shape] = {
        "embeddings.patch_embedding.weight": (w, 3, p, p),
        "embeddings.patch_embedding.bias": (w,),
        "embeddings.position_embedding.weight": (config.num_image_tokens, w),
    }
    for i in range(v.depth):
        layer = f"encoder.layers.{i}."
        for norm in ("layer_norm1", "layer_norm2"):
            keys[f"{layer}{norm}.weight"] = (w,)
            keys[f"{layer}{norm}.bias"] = (w,)
        for proj in ("q_proj", "k_proj", "v_proj", "out_proj"):
            keys[f"{layer}self_attn.{proj}.weight"] = (w, w)
            keys[f"{layer}self_attn.{proj}.bias"] = (w,)
        keys[f"{layer}mlp.fc1.weight"] = (m, w)
        keys[f"{layer}mlp.fc1.bias"] = (m,)
        keys[f"{layer}mlp.fc2.weight"] = (w, m)
        keys[f"{layer}mlp.fc2.bias"] = (w,)
    keys["post_layernorm.weight"] = (w,)
    keys["post_layernorm.bias"] = (w,)
    return {VISION + k: s for k, s in keys.items()}


def _cnn_vision(config: Pi05Config) -> dict[str, Shape]:
    """The conv tower's tensors (`tau/backbone/cnn.py`, ours): stride-2 stages, residual blocks, positions."""
    w = config.vision.width
    keys: dict[str, Shape] = {}
    for i, (c_in, c) in enumerate(cnn_stages(config.vision)):
        stage = f"embeddings.down.{i}."
        keys |= {f"{stage}conv.weight": (c, c_in, 3, 3), f"{stage}conv.bias": (c,)}
        keys |= {f"{stage}norm.weight": (c,), f"{stage}norm.bias": (c,)}
    keys["embeddings.position_embedding.weight"] = (config.num_image_tokens, w)
    for j in range(config.vision.depth):
        for k in ("1", "2"):
            block = f"encoder.layers.{j}."
            keys |= {f"{block}norm{k}.weight": (w,), f"{block}norm{k}.bias": (w,)}
            keys |= {f"{block}conv{k}.weight": (w, w, 3, 3), f"{block}conv{k}.bias": (w,)}
    keys |= {"post_layernorm.weight": (w,), "post_layernorm.bias": (w,)}
    return {VISION + k: s for k, s in keys.items()}


def _norm(name: str, width: int, adaptive: bool) -> dict[str, Shape]:
    """Gemma RMSNorm (`weight`, (W,)) or π0.5's adaRMSNorm (`dense`, Linear(W -> 3W))."""
    if adaptive:
        return {f"{name}.dense.weight": (3 * width, width), f"{name}.dense.bias": (3 * width,)}
    return {f"{name}.weight": (width,)}


def _gemma(spec: GemmaSpec, prefix: str, vocab: int | None, adaptive: bool) -> dict[str, Shape]:
    w, m = spec.width, spec.mlp_dim
    q, kv = spec.num_heads * spec.head_dim, spec.num_kv_heads * spec.head_dim
    keys: dict[str, Shape] = {} if vocab is None else {"embed_tokens.weight": (vocab, w)}
    for i in range(spec.depth):
        layer = f"layers.{i}."
        keys[f"{layer}self_attn.q_proj.weight"] = (q, w)
        keys[f"{layer}self_attn.k_proj.weight"] = (kv, w)
        keys[f"{layer}self_attn.v_proj.weight"] = (kv, w)
        keys[f"{layer}self_attn.o_proj.weight"] = (w, q)
        keys[f"{layer}mlp.gate_proj.weight"] = (m, w)
        keys[f"{layer}mlp.up_proj.weight"] = (m, w)
        keys[f"{layer}mlp.down_proj.weight"] = (w, m)
        keys.update(_norm(f"{layer}input_layernorm", w, adaptive))
        keys.update(_norm(f"{layer}post_attention_layernorm", w, adaptive))
    keys.update(_norm("norm", w, adaptive))
    return {prefix + k: s for k, s in keys.items()}


def _linear(name: str, out_dim: int, in_dim: int) -> dict[str, Shape]:
    return {f"{name}.weight": (out_dim, in_dim), f"{name}.bias": (out_dim,)}


def _heads(config: Pi05Config) -> dict[str, Shape]:
    a, we = config.max_action_dim, config.expert.width
    keys = {**_linear("action_in_proj", we, a), **_linear("action_out_proj", a, we)}
    if config.arch == "pi0":
        keys.update(_linear("state_proj", we, a))
        keys.update(_linear("action_time_mlp_in", we, 2 * we))
        keys.update(_linear("action_time_mlp_out", we, we))
        return keys
    keys.update(_linear("time_mlp_in", we, we))
    keys.update(_linear("time_mlp_out", we, we))
    if config.state_encoding == "continuous":  # τ's from-scratch sizes; no openpi/LeRobot equivalent
        keys.update(_linear("state_proj", config.vlm.width, a))
    return keys


def key_table(config: Pi05Config) -> dict[str, Shape]:
    """Canonical name -> shape of every tensor the model holds, in state_dict order."""
    return {
        **_vision(config),
        **_linear(PROJECTOR.removesuffix("."), config.vlm.width, config.vision.width),
        **_gemma(config.vlm, LANGUAGE_MODEL, config.vocab_size, adaptive=False),
        **_gemma(config.expert, EXPERT, None, adaptive=config.arch == "pi05"),
        **_heads(config),
    }


def file_only_keys(config: Pi05Config) -> dict[str, Shape]:
    """Names openpi and LeRobot files hold beyond the table: the tied LM head and the unused expert head."""
    return {LM_HEAD: (config.vocab_size, config.vlm.width), EXPERT_LM_HEAD: (config.vocab_size, config.expert.width)}


def part_of(name: str) -> str:
    for prefix, part in (
        (VISION, "vision_tower"),
        (PROJECTOR, "multi_modal_projector"),
        (LANGUAGE_MODEL, "language_model"),
        (EXPERT, "gemma_expert"),
    ):
        if name.startswith(prefix):
            return part
    return "file_only" if name in (LM_HEAD, EXPERT_LM_HEAD) else "heads"


def check_model_keys(model) -> None:
    """Raise KeyTableError unless the model's state_dict names and shapes are exactly the table's."""
    table = key_table(model.config)
    actual = {name: tuple(t.shape) for name, t in model.state_dict().items()}
    missing = sorted(set(table) - set(actual))
    extra = sorted(set(actual) - set(table))
    wrong = sorted(k for k in set(table) & set(actual) if table[k] != actual[k])
    if missing or extra or wrong:
        import transformers

        raise KeyTableError(
            f"the model's parameters differ from the key table (transformers {transformers.__version__}): "
            f"{len(missing)} names only in the table (first: {missing[:3]}), {len(extra)} only in the model "
            f"(first: {extra[:3]}), {len(wrong)} shapes differ (first: {[(k, table[k], actual[k]) for k in wrong[:3]]})"
        )
