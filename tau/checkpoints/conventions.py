"""The conventions a set of weights was trained with; they travel with the checkpoint.

Weights trained one way must be run that way: openpi trains over all 32 padded action dims and
integrates all 32 when sampling, so masking the padded dims (this project's default for models it
trains itself) changes a real action by O(1) on openpi's weights. A checkpoint therefore carries:

| field | openpi π0.5 | openpi π0 | LeRobot pi05 | LeRobot pi0 |
|---|---|---|---|---|
| loss_over_padded_dims | True | True | True | True |
| state_encoding | text | suffix | text | suffix |
| pad_state_in_prompt | False | False | True | False |
| max_token_len | 200 | 48 | tokenizer_max_length (200) | tokenizer_max_length (48) |
| normalization | quantile | mean_std | normalization_mapping (QUANTILES) | normalization_mapping (MEAN_STD) |
| action_dim | the norm stats' width (else max_action_dim) | same | same | same |

Sources: openpi `src/openpi/models/pi0_config.py` (max_token_len 200 / 48), `src/openpi/training/config.py`
(`use_quantile_norm = model_type != PI0`), `src/openpi/transforms.py` (state tokenized before padding);
LeRobot `src/lerobot/policies/pi05/processor_pi05.py` (state padded to max_state_dim, then tokenized),
`configuration_pi05.py` / `configuration_pi0.py` (normalization_mapping, tokenizer_max_length).

The sampling time grid is not a per-checkpoint convention: every model samples at openpi's float32
accumulated times (`tau/backbone/flow.py` says why).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from tau.backbone.config import STATE_ENCODINGS, Pi05Config
from tau.checkpoints.norm_stats import NORMALIZATIONS

# Pi05Config fields that are conventions (the rest are sizes or compute settings).
CONFIG_FIELDS = (
    "loss_over_padded_dims",
    "state_encoding",
    "pad_state_in_prompt",
    "max_token_len",
    "action_dim",
    "max_action_dim",
    "action_horizon",
)


@dataclass(frozen=True)
class Conventions:
    """Args:
    loss_over_padded_dims: the loss averages all max_action_dim dims and sampling integrates them all.
    state_encoding: "text" (π0.5 bins in the prompt), "continuous" (τ's prefix token), "suffix" (π0),
        "none" (no state input; an ablation).
    pad_state_in_prompt: the state is padded to max_action_dim before it is discretized (LeRobot).
    max_token_len: prompt length.
    action_dim: the robot's real action (and state) dims.
    max_action_dim: padded width the model sees (32 for openpi and LeRobot).
    action_horizon: actions per chunk the weights were trained to predict.
    normalization: "quantile" (π0.5) or "mean_std" (π0) for state and actions.
    """

    loss_over_padded_dims: bool
    state_encoding: str
    pad_state_in_prompt: bool
    max_token_len: int
    action_dim: int
    max_action_dim: int
    action_horizon: int
    normalization: str

    def __post_init__(self) -> None:
        if self.state_encoding not in STATE_ENCODINGS:
            raise ValueError(f"conventions.state_encoding={self.state_encoding!r}; expected one of {STATE_ENCODINGS}")
        if self.normalization not in NORMALIZATIONS:
            raise ValueError(f"conventions.normalization={self.normalization!r}; expected one of {NORMALIZATIONS}")
        for name in ("max_token_len", "action_dim", "max_action_dim", "action_horizon"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
                raise ValueError(f"conventions.{name} must be a positive int, got {value!r}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict, where: str = "conventions") -> Conventions:
        known = {f.name for f in dataclasses.fields(cls)}
        unknown, missing = sorted(set(values) - known), sorted(known - set(values))
        if unknown or missing:
            raise ValueError(f"{where}: unknown fields {unknown}, missing fields {missing}")
        return cls(**values)

    @classmethod
    def of_config(cls, config: Pi05Config, normalization: str) -> Conventions:
        return cls(**{name: getattr(config, name) for name in CONFIG_FIELDS}, normalization=normalization)

    def apply(self, config: Pi05Config) -> Pi05Config:
        """`config` with the convention fields replaced by these."""
        return dataclasses.replace(config, **{name: getattr(self, name) for name in CONFIG_FIELDS})

    def differences(self, config: Pi05Config) -> dict[str, tuple[object, object]]:
        """field -> (config's value, these conventions' value) where they differ."""
        return {
            name: (getattr(config, name), getattr(self, name))
            for name in CONFIG_FIELDS
            if getattr(config, name) != getattr(self, name)
        }


def reference_conventions(
    layout: str,
    arch: str,
    *,
    max_action_dim: int,
    action_horizon: int,
    action_dim: int | None,
    max_token_len: int | None = None,
    normalization: str | None = None,
) -> Conventions:
    """The conventions openpi or LeRobot weights were trained with (table above)."""
    return Conventions(
        loss_over_padded_dims=True,
        state_encoding="suffix" if arch == "pi0" else "text",
        pad_state_in_prompt=layout == "lerobot" and arch == "pi05",
        max_token_len=max_token_len or (48 if arch == "pi0" else 200),
        action_dim=action_dim or max_action_dim,
        max_action_dim=max_action_dim,
        action_horizon=action_horizon,
        normalization=normalization or ("mean_std" if arch == "pi0" else "quantile"),
    )
