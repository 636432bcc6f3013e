"""TacAura-Sim tests: need mujoco 4.0.x (a core dependency); rendering headless through EGL."""

import importlib.util
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is first imported

if importlib.util.find_spec("mujoco") is None:  # an install without mujoco skips these tests
    collect_ignore_glob = ["test_*.py"]
