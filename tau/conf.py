"""Helpers for the Hydra configs in conf/: resolvers and composition outside a Hydra run."""

from __future__ import annotations

from omegaconf import OmegaConf

from tau.ssl import VIEWS


def view_cameras(view: str) -> list[str]:
    """ssl.view -> the supervision camera(s) whose future frames are the SSL targets."""
    if view not in VIEWS:
        raise ValueError(f"ssl.view={view!r}: expected one of {tuple(VIEWS)}")
    return list(VIEWS[view])


def register_resolvers() -> None:
    """Idempotent; called by train.py / eval.py and by tests before a config is resolved."""
    if not OmegaConf.has_resolver("tau_view_cameras"):
        OmegaConf.register_new_resolver("tau_view_cameras", view_cameras)
