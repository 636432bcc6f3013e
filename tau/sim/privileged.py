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


def privileged_stats(rec, what: str, dim: int = PRIVILEGED_DIM) -> tuple[np.ndarray, np.ndarray]:
    """The data set's mean and std of observation.privileged, checked: `rec` {"mean", "std"} (meta/stats.json's
    'observation.privileged' entry) -> (mean, std), float32 (dim,) each, finite, std >= 0.

    `what` names the switch that needs them, for the error."""
    rec = rec or {}
    mean, std = (np.asarray(rec.get(k, []), dtype=np.float32) for k in ("mean", "std"))
    shape = (dim,)
    if mean.shape != shape or std.shape != shape or not np.isfinite(mean).all() or not np.isfinite(std).all():
        raise ValueError(
            f"{what} needs the data set's mean and std of {PRIVILEGED_KEY}, shape {shape}, finite, std >= 0 "
            f"(meta/stats.json '{PRIVILEGED_KEY}'); got {rec or 'none'}"
        )
    if (std < 0).any():
        raise ValueError(f"{what}: the std of {PRIVILEGED_KEY} must be >= 0; got {std.tolist()}")
    return mean, std
