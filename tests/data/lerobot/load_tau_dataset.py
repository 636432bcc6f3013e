"""Run by LeRobot's own venv (tests/data/test_lerobot_compat.py): LeRobot 0.4.4 loads a τ data set.

python load_tau_dataset.py ROOT INDEX [INDEX ...]  -> prints one JSON line per index
"""

import json
import sys

import lerobot
from lerobot.datasets.lerobot_dataset import LeRobotDataset

ds = LeRobotDataset("local/tau", root=sys.argv[1], video_backend="pyav")
out = {"version": lerobot.__version__, "num_frames": ds.num_frames, "num_episodes": ds.num_episodes, "items": []}
for index in map(int, sys.argv[2:]):
    item = ds[index]
    out["items"].append(
        {
            "index": index,
            "episode_index": int(item["episode_index"]),
            "frame_index": int(item["frame_index"]),
            "task": item["task"],
            "tactile_left": item["observation.tactile.left"].tolist(),
            "tactile_right": item["observation.tactile.right"].tolist(),
            "state": item["observation.state"].tolist(),
            "action": item["action"].tolist(),
            "front": item["observation.images.front"].tolist(),  # (3, H, W) float in [0, 1]
        }
    )
print(json.dumps(out))
