"""The model seam (`tau.models.base`) and the built-in models: τ (`tau.model.TauModel`), π0.5 and π0.

A new model is one folder here (`tau/models/<name>/`, a `BaseModel` subclass and its config
dataclass) plus `conf/model/<name>.yaml` with its `_target_`: README, "Extending τ".
"""

import tau.model  # noqa: F401  (τ registers itself; after pi05, which it extends)
from tau.models.base import (
    MODELS,
    BaseModel,
    build_model,
    count_parameters,
    is_training_only,
    model_config,
    model_spec,
    resolve_model_class,
)
from tau.models.pi0 import Pi0, Pi0ModelConfig
from tau.models.pi05 import Pi05, Pi05ModelConfig
from tau.models.privileged import PrivilegedPolicy  # noqa: F401  (ladder rung 3: an analysis model, never a default)

# isort: split
# The paper's Table 1 baselines (they register themselves; after pi05, which two of them extend).
from tau.models.forceflow import ForceFlowConfig, ForceFlowModel
from tau.models.forcevla import ForceVLAConfig, ForceVLAModel
from tau.models.trex import TRexConfig, TRexModel

__all__ = [
    "MODELS",
    "BaseModel",
    "ForceFlowConfig",
    "ForceFlowModel",
    "ForceVLAConfig",
    "ForceVLAModel",
    "Pi0",
    "Pi0ModelConfig",
    "Pi05",
    "Pi05ModelConfig",
    "TRexConfig",
    "TRexModel",
    "build_model",
    "count_parameters",
    "is_training_only",
    "model_config",
    "model_spec",
    "resolve_model_class",
]
