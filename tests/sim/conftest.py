"""TacAura-Sim tests: need the `sim` extra (mujoco 4.0.x); rendering headless through EGL."""

import importlib.util
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before mujoco is first imported

if importlib.util.find_spec("mujoco") is None:  # without the sim extra these tests are not collected
    collect_ignore_glob = ["test_*.py"]
