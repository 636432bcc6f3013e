"""π0 as a model of the seam: π0.5's reading of the τ sample with π0's backbone.

The backbone (`tau.backbone.Pi0Model`) puts the normalized state in the suffix (a `state_proj`
token) and mixes time and actions in the action-time MLP; the prompt is the task alone, 48 tokens
(openpi `Pi0Config`). Everything the seam needs (observation, loss over `action_is_pad`, sampling,
noise and time) is `tau.models.pi05.Pi05`'s; this class changes the backbone default and the check.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from tau.backbone import SIZES, Pi05Config
from tau.models.pi05 import Pi05, Pi05ModelConfig


@dataclass
class Pi0ModelConfig(Pi05ModelConfig):
    """Args: those of `Pi05ModelConfig`, with a π0 backbone (`backbone.arch="pi0"`, conf/backbone/pi0.yaml)."""

    backbone: Pi05Config = field(default_factory=lambda: SIZES["pi0"])


class Pi0(Pi05):
    config_class = Pi0ModelConfig
    name = "pi0"
    arch = "pi0"
