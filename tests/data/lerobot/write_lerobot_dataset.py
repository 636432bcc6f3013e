"""Run by LeRobot's own venv (tests/data/test_lerobot_compat.py): LeRobot 0.4.4 writes a data set with
τ's features through its own create / add_frame / save_episode / finalize.

    python write_lerobot_dataset.py ROOT
The values are simple functions of (episode, frame): the test imports `expected_frame` to check them.
"""

import sys

import numpy as np

LENGTHS = (14, 12, 16)
TASKS = ("insert the plug into the socket", "press the stamp onto the paper")
CAMERAS = ("front", "side", "wrist")


def expected_frame(ep: int, t: int) -> dict:
    img = np.full((32, 32, 3), 40 * ep + 3 * t, np.uint8)
    maps = np.zeros((3, 8, 10), np.float32)
    maps[0, 3:5, 4:6] = 0.1 * (t + 1)
    maps[1, 3:5, 4:6] = 0.02 * t
    maps[2, 3:5, 4:6] = -0.01 * t
    return {
        **{f"observation.images.{c}": img for c in CAMERAS},
        "observation.tactile.left": maps,
        "observation.tactile.right": maps[:, ::-1].copy(),
        "observation.state": (np.arange(8) * 0.1 + 0.01 * t + ep).astype(np.float32),
        "action": (np.arange(8) * 0.1 + 0.01 * (t + 1) + ep).astype(np.float32),
    }


def main(root: str) -> None:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset  # here: the test imports expected_frame without it

    video = {"dtype": "video", "shape": (32, 32, 3), "names": ["height", "width", "channels"]}
    tactile = {"dtype": "float32", "shape": (3, 8, 10), "names": ["channels", "height", "width"]}
    features = {f"observation.images.{c}": video for c in CAMERAS}
    features.update({"observation.tactile.left": tactile, "observation.tactile.right": tactile})
    features["observation.state"] = {"dtype": "float32", "shape": (8,), "names": None}
    features["action"] = {"dtype": "float32", "shape": (8,), "names": None}
    ds = LeRobotDataset.create(
        "local/from_lerobot", fps=10, features=features, root=root, robot_type="franka_fr3", video_backend="pyav"
    )
    for ep, n in enumerate(LENGTHS):
        for t in range(n):
            ds.add_frame({**expected_frame(ep, t), "task": TASKS[ep % 2]})
        ds.save_episode()
    ds.finalize()
    print("WROTE", root)


if __name__ == "__main__":
    main(sys.argv[1])
