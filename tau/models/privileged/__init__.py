"""An analysis model, never a default: π0.5's action head on privileged object state (learnability ladder rung 3)."""

from tau.models.privileged.model import PrivilegedConfig, PrivilegedPolicy

__all__ = ["PrivilegedConfig", "PrivilegedPolicy"]
