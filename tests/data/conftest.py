"""Fixtures: one tiny τ data set per session (read-only), and fresh copies for tests that corrupt it."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from datamodules.testing import write_tiny_dataset


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory) -> Path:
    """A 4-episode set (lengths 12, 9, 15, 10); do not modify it."""
    return write_tiny_dataset(tmp_path_factory.mktemp("tiny") / "ds")


@pytest.fixture
def tiny_copy(tiny_root, tmp_path) -> Path:
    """A private copy to corrupt."""
    dst = tmp_path / "copy"
    shutil.copytree(tiny_root, dst)
    return dst
