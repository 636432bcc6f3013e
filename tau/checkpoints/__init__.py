"""π0.5 / π0 checkpoints: openpi's and LeRobot's layouts, strict loading, conversion, norm stats.

    model, report, info = load_model(DIR)                      # build + fill (bf16, fp32 norms), strict
    report, info = load_weights(model, DIR)                    # into a built model
    save_checkpoint(model, OUT, layout="lerobot", norm_stats=stats)
    convert(IN, OUT, src="openpi", dst="lerobot")
    stats = read_openpi_norm_stats(DIR / "assets" / ID)         # {"observation.state": {mean, std, q01, q99}, ...}
    python -m tau.checkpoints convert --from openpi --to lerobot IN OUT
    python -m tau.checkpoints inspect DIR

See docs/interfaces.md ("Checkpoints") and the README ("Pretrained weights").
"""

from tau.backbone.precision import apply_precision
from tau.checkpoints.conventions import Conventions, reference_conventions
from tau.checkpoints.errors import (
    CheckpointError,
    KeyTableError,
    LayoutError,
    MissingKeysError,
    NormStatsDimError,
    NormStatsError,
    ShapeMismatchError,
    TiedEmbeddingError,
    UnexpectedKeysError,
)
from tau.checkpoints.init import (
    backbone_config_for_init,
    build_backbone,
    check_init_norm_stats,
    init_backbone,
    init_tau,
    refill_vision_copies,
)
from tau.checkpoints.keys import check_model_keys, key_table
from tau.checkpoints.layouts import LAYOUTS
from tau.checkpoints.load import (
    CheckpointInfo,
    LoadReport,
    load_model,
    load_weights,
    read_checkpoint,
)
from tau.checkpoints.norm_stats import (
    check_norm_stats_dims,
    normalize,
    read_lerobot_norm_stats,
    read_openpi_norm_stats,
    unnormalize,
    write_openpi_norm_stats,
)
from tau.checkpoints.save import convert, save_checkpoint

__all__ = [
    "LAYOUTS",
    "CheckpointError",
    "CheckpointInfo",
    "Conventions",
    "KeyTableError",
    "LayoutError",
    "LoadReport",
    "MissingKeysError",
    "NormStatsDimError",
    "NormStatsError",
    "ShapeMismatchError",
    "TiedEmbeddingError",
    "UnexpectedKeysError",
    "apply_precision",
    "backbone_config_for_init",
    "build_backbone",
    "check_init_norm_stats",
    "check_model_keys",
    "check_norm_stats_dims",
    "convert",
    "init_backbone",
    "init_tau",
    "key_table",
    "load_model",
    "load_weights",
    "normalize",
    "read_checkpoint",
    "read_lerobot_norm_stats",
    "read_openpi_norm_stats",
    "reference_conventions",
    "refill_vision_copies",
    "save_checkpoint",
    "unnormalize",
    "write_openpi_norm_stats",
]
