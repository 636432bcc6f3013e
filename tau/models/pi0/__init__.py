"""π0 on the model seam: `model=pi0 backbone=pi0` (the backbone's π0: `tau/backbone/pi0.py`)."""

from tau.models.pi0.model import Pi0, Pi0ModelConfig

__all__ = ["Pi0", "Pi0ModelConfig"]
