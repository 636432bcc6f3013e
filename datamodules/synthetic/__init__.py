"""SynthSim: the numpy-only simulator of TacAura-like contact-rich episodes (τ's second simulator,
beside the MuJoCo TacAura-Sim in tau/sim), and the data sets and raw recordings it generates.

Four tasks as in the paper's suite (plug insertion, USB insertion, stamp press, whiteboard erasing;
instructions from the task registry, tau/sim/registry.py), each in three stages (grasp/pick,
align/contact, insert/stamp/wipe; label 0 = retreat). A scripted teleoperator drives the commanded
(leader) end-effector pose; the follower tracks it one step later but is blocked by surfaces, so
during contact the command penetrates the surface. That is how a real leader-follower rig behaves,
and it is what makes touch necessary:

* the cameras show the target (a coloured socket / port / paper / marked region at a random place),
  the object and the gripper, so *where to go* is visual;
* the surface height, the in-hand offset of the grasped object and the pressing depth are invisible
  (the target is drawn flat; the offset is sub-pixel), but the tactile maps show them: the normal map
  is a gel-like Gaussian whose amplitude grows with the grip and contact forces and whose centre moves
  with the in-hand offset, the shear maps carry the tangential force (insertion chamfer push, wiping
  friction) and the vertical reaction. The operator stops descending when contact is felt, presses
  until a force is reached, and corrects the insertion along the shear.

Action = commanded joints (7 from a fixed smooth arm map of the commanded pose + commanded gripper),
state = measured joints; action - state is the penetration/velocity the policy must infer.

The simulator's parts: `world` (scene, physical state, contact physics), `operator` (the scripted
teleoperator and the arm kinematics), `render` (three cameras), `touch` (the fingertip sensors),
`episodes` (one seeded episode); its outputs: `dataset` (a LeRobot v3 data set, cached) and `raw`
(a raw multi-rate recording for the converter); `cli`:

    python -m datamodules.synthetic --out DIR --episodes N [--seed S] [--image-size 64] [--overwrite]
    python -m datamodules.synthetic --out RAW_DIR --episodes N --raw     # raw multi-rate recording

`ensure_dataset(root, episodes, seed, image_size)` generates into root unless a data set made with the
same parameters is already there (parameters are stored in ``meta/synthetic.json``).
"""

from datamodules.synthetic.cli import main
from datamodules.synthetic.dataset import (
    PARAMS_FILE,
    add_episode,
    ensure_dataset,
    is_cached,
    read_params,
    write_dataset,
)
from datamodules.synthetic.episodes import (
    GENERATOR_VERSION,
    TASK_ORDER,
    TASKS,
    Episode,
    SyntheticConfig,
    generate_episode,
    plan_episode,
)
from datamodules.synthetic.raw import RawRecordingConfig, write_raw_recording
from datamodules.synthetic.render import CAMERAS
from tau.sensors import SENSORS

__all__ = [
    "CAMERAS",
    "GENERATOR_VERSION",
    "PARAMS_FILE",
    "SENSORS",
    "TASKS",
    "TASK_ORDER",
    "Episode",
    "RawRecordingConfig",
    "SyntheticConfig",
    "add_episode",
    "ensure_dataset",
    "generate_episode",
    "is_cached",
    "main",
    "plan_episode",
    "read_params",
    "write_dataset",
    "write_raw_recording",
]
