"""Named errors of checkpoint reading, writing and checking.

A strict load that finds problems raises the most specific error for the worst problem found
(embedding > shape > missing > unexpected), and its message is the whole load report, so one
run shows everything that is wrong with a file.
"""

from __future__ import annotations


class CheckpointError(ValueError):
    """Base class: a checkpoint that cannot be used as it is."""


class LayoutError(CheckpointError):
    """The directory is not the layout it was said to be, or its config.json is unusable."""


class MissingKeysError(CheckpointError):
    """The file lacks tensors the model needs (they would stay randomly initialized)."""


class UnexpectedKeysError(CheckpointError):
    """The file holds tensors the model has no place for."""


class ShapeMismatchError(CheckpointError):
    """A tensor's shape differs from what the (inferred) configuration gives it."""


class TiedEmbeddingError(CheckpointError):
    """The token embedding is neither stored nor recoverable from the tied `lm_head`, or the two differ.

    openpi and LeRobot write the file with `safetensors.torch.save_model`, which keeps the tied
    tensor once, as `paligemma_with_expert.paligemma.lm_head.weight`; a plain non-strict load would
    leave `embed_tokens` random and shift the loss without a word.
    """


class KeyTableError(RuntimeError):
    """The model's own parameter names or shapes differ from the key table (e.g. a transformers version
    that nests SigLIP differently): a bug to fix in the code, not in the checkpoint."""


class NormStatsError(ValueError):
    """Normalization statistics that are malformed or do not fit the data."""


class NormStatsDimError(NormStatsError):
    """The statistics' width for a key differs from the data's dimension for that key."""
