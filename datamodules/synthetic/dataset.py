"""SynthSim's data set on disk: generate into a LeRobot v3 set (atomic), cached by its parameters.

The parameters (with GENERATOR_VERSION) are written as meta/synthetic.json inside the writer's atomic
write, so a set on disk always carries the record of what made it. `ensure_dataset` reuses a set
with the same record, regenerates one this generator made with others, and refuses anything else.
"""

from __future__ import annotations

import json
from pathlib import Path

from datamodules.synthetic.episodes import Episode, SyntheticConfig, generate_episode
from datamodules.synthetic.render import CAMERAS
from tau.sensors import SENSORS, feature_key

PARAMS_FILE = "meta/synthetic.json"


def read_params(root: Path) -> dict | None:
    try:
        return json.loads((root / PARAMS_FILE).read_text())
    except (OSError, ValueError):
        return None


def is_cached(root: Path, config: SyntheticConfig) -> bool:
    """A complete data set (info.json is written last) made with exactly these parameters."""
    return (root / "meta" / "info.json").is_file() and read_params(root) == config.params()


def write_dataset(root: str | Path, config: SyntheticConfig, overwrite: bool = False, progress: bool = False) -> Path:
    """Generate ``config.episodes`` episodes into a LeRobot v3 data set at root (atomic).

    overwrite=True replaces only a data set this program wrote (datamodules.format.writer)."""
    from tqdm import tqdm

    from datamodules.format import DatasetWriter, tau_features
    from datamodules.stats import StatsMetaWriter

    root = Path(root)
    features = tau_features(
        cameras=dict.fromkeys(CAMERAS, (config.image_size, config.image_size)), tactile_shape=(3, *config.tactile_shape)
    )
    writer = DatasetWriter.create(
        root, fps=10, features=features, robot_type="franka_fr3", overwrite=overwrite, meta_writer=StatsMetaWriter()
    )
    try:
        for index in tqdm(range(config.episodes), desc="synthetic episodes", disable=not progress):
            add_episode(writer, generate_episode(config, index))
        return writer.finalize(extra_meta={Path(PARAMS_FILE).name: config.params()})
    except BaseException:
        writer.abort()
        raise


def add_episode(writer, episode: Episode) -> None:
    for t in range(len(episode)):
        frame = {f"observation.images.{cam}": episode.images[cam][t] for cam in CAMERAS}
        frame.update({feature_key(s): episode.tactile[s][t] for s in SENSORS})
        frame.update({"observation.state": episode.state[t], "action": episode.action[t], "stage": episode.stage[t]})
        writer.add_frame(frame, task=episode.task)
    writer.save_episode()


def ensure_dataset(root: str | Path, episodes: int = 40, seed: int = 0, image_size: int = 64) -> Path:
    """Return root, generating the synthetic data set there unless one with these parameters exists.

    A data set this generator made with other parameters (or an older generator version) is
    replaced; a root that is neither missing, empty nor such a set is refused, naming what is there.
    """
    from datamodules.errors import DatasetExistsError
    from datamodules.format import why_not_replaceable

    root = Path(root)
    config = SyntheticConfig(episodes=episodes, seed=seed, image_size=image_size)
    if is_cached(root, config):
        return root
    occupied = root.exists() and (not root.is_dir() or any(root.iterdir()))
    if occupied and read_params(root) is None:
        what = why_not_replaceable(root) or "it is a data set, but not one this generator made"
        raise DatasetExistsError(
            f"root is not a synthetic data set (no {PARAMS_FILE}); refusing to generate into it: {what}",
            file=root,
        )
    return write_dataset(root, config, overwrite=occupied)
