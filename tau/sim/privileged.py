"""The layout of TacAura-Sim's recorded privileged object state, without the simulator (no mujoco import).

`tau.sim.collect` records it; the analysis model (`tau/models/privileged/`), the object-state auxiliary loss
(`Pi05ModelConfig.object_aux`) and the perception read-out (`tau.sim.perception`) read it.
"""

from __future__ import annotations

import numpy as np

# The privileged object state recorded per frame as `observation.privileged` (float32, PRIVILEGED_DIM):
# what the scripted expert reads, for the analysis model of ladder rung 3 (tau/models/privileged/) and
# the training-only targets of `object_aux`, never a policy input otherwise. Units are fixed here so the vector is O(1) without data statistics:
# positions in dm relative to WORKSPACE_ORIGIN, the object-minus-TCP offset in cm (the grasp and the
# in-hand slip live at mm scale), rotations as the first two columns of the rotation matrix (6D), the
# face-surface contact force in units of 10 N, the erased fraction of the board.
PRIVILEGED_KEY = "observation.privileged"
PRIVILEGED_LAYOUT = (
    ("tcp_pos_dm", 3),
    ("obj_pos_dm", 3),
    ("obj_rot6", 6),
    ("target_pos_dm", 3),
    ("target_rot6", 6),
    ("obj_minus_tcp_cm", 3),
    ("face_force_10n", 1),
    ("coverage", 1),
)
PRIVILEGED_DIM = sum(n for _, n in PRIVILEGED_LAYOUT)
# PRIVILEGED_LAYOUT's names -> their slices of the vector (read-only by convention)
PRIVILEGED_SLICES = {
    name: slice(end - n, end)
    for (name, n), end in zip(PRIVILEGED_LAYOUT, np.cumsum([n for _, n in PRIVILEGED_LAYOUT]).tolist())
}
WORKSPACE_ORIGIN = np.array([0.5, 0.0, 0.0])  # m, robot base frame: the middle of the placement ranges
