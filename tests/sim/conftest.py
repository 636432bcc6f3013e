"""TacAura-Sim tests: need mujoco 4.0.x (a core dependency); rendering headless through EGL (tests/conftest.py)."""

import importlib.util

if importlib.util.find_spec("mujoco") is None:  # an install without mujoco skips these tests
    collect_ignore_glob = ["test_*.py"]

# Load torch's compiler stack (torch._dynamo imports triton, which bundles its own LLVM) before any test
# renders: once Mesa's llvmpipe (EGL on CPU) has loaded its LLVM into the process, importing triton
# crashes it (a segmentation fault in triton/knobs.py). Tests that render and then build an optimizer
# or import tau.conf in the same process need this order; the commands keep it by importing torch
# before they render (eval.py's workers build the policy before the env).
if importlib.util.find_spec("torch") is not None:
    import torch._dynamo  # noqa: F401
