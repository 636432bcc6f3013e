"""Settings for sharded (FSDP) training of the 2B π0.5 + τ.

FSDP gathers a unit's parameters when the unit's `forward` runs. The mixture-of-transformers layer
drives the attention projections and norms of both streams itself (one joint attention per layer),
so a whole `GemmaDecoderLayer` is never called as a module; the units are therefore the modules
whose `forward` *is* called: the Gemma MLPs (the bulk of the 2B weights: 18 x 3 x 2048 x 16384)
and the SigLIP encoder layers (vision tower, touch encoder, frozen target encoder). Attention
projections, embeddings and heads stay in the root unit. The same classes are the activation
checkpointing units.
"""

from __future__ import annotations


def fsdp_layer_classes() -> set[type]:
    from transformers.models.siglip.modeling_siglip import SiglipEncoderLayer

    from tau.backbone.gemma import GemmaMLP

    return {GemmaMLP, SiglipEncoderLayer}
