"""TacAuraDataModule: the τ sample (docs/interfaces.md, "The τ sample") from a LeRobot v3 data set.

For frame t of an episode of length T, with horizon H and future offsets Δ_1..Δ_K:
  images[cam]            policy cameras at t, resize-with-pad to R, [-1, 1], augmented in training
  current_target_images  supervision view(s) at t, never augmented (JEPA targets)
  future_images          supervision view(s) at min(t+Δk, T-1), never augmented
  tactile / future_tactile  [left, right] at t / min(t+Δk, T-1), normalized, pad-resized to Rt
  state, actions         normalized; actions a[t : t+H] (absolute, or relative to the state at t with
                         data.action_mode=delta), the last action repeated past T-1
  action_is_pad (H,), future_is_pad (K,)   True where the index ran past the episode end
Every transform is `tau.processor.Processor`'s, the one the policy runs at inference.

Setup, before any sample: the statistics are loaded and validated (a missing or outdated statistics
file is recomputed with a message, into `stats_dir` (the run directory), never into the data set);
episodes are filtered by `tasks` and split train/val per task (stratified, seeded; no frame of a val
episode is in train); the numeric columns of every episode the run reads are checked (NaN/inf,
timestamps), and c̄ of Eq. 8 is computed on the training episodes' maps as the model sees them
(`datamodules.cbar`). Each DataLoader worker opens its own decoders and keeps an LRU cache of
decoded episodes bounded by `cache_mb`.
"""

from __future__ import annotations

import difflib
import logging
import math
import os
import sys
from collections import OrderedDict
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from datamodules.cbar import scan_episodes
from datamodules.errors import CameraNotFoundError, DataError, MissingStreamError, SchemaError
from datamodules.format.reader import LeRobotDataset
from datamodules.sampler import ResumableSampler
from datamodules.stats import (
    NORM_KEYS,
    Normalizer,
    StatsConfig,
    action_chunk_stats,
    check_stats,
    check_tau_stats,
    compute_stats,
    tactile_scales,
    write_stats,
)
from datamodules.transforms import AugmentConfig, augment_image, is_wrist_camera
from tau import sensors
from tau.processor import ACTION_MODES, Processor, delta_mask

log = logging.getLogger(__name__)
STATE_KEY, ACTION_KEY = NORM_KEYS
# Optional per-frame features passed through raw (float32, not normalized) as sample[name] when the data set
# has them: TacAura-Sim's privileged object state, read only by the analysis model tau/models/privileged/.
PASSTHROUGH_KEYS = {"privileged": "observation.privileged"}


@dataclass
class TacAuraDataConfig:
    """The data node (`data.*`): the one source of the DataModule's settings.

    Args:
    root: data set directory (LeRobot v3).
    cameras: policy cameras (names after "observation.images.").
    target_cameras: supervision view(s) whose future frames are the JEPA targets.
    image_size: model image resolution R (64 for tiny, 224 for π0.5).
    tactile_size: tactile resolution Rt; None means image_size.
    action_horizon: H, length of the action chunk.
    future_offsets: Δk in frames (each >= 1, distinct).
    batch_size, num_workers, pin_memory: DataLoader settings (batch_size at most the training frames).
    val_fraction: share of each task's episodes held out (at least one per task with >= 2 episodes);
        0 = no validation split.
    split_seed: seed of the episode split; seed: seed of shuffling and augmentation.
    augment: π0.5 image augmentation on the policy cameras in training.
    cache_mb: per-worker budget of decoded episodes kept in memory.
    action_mode: "absolute" (a[t:t+H] as recorded) | "delta" (the first `delta_joints` dims minus the
        state at t, the gripper absolute; normalized with the delta actions' statistics).
    delta_joints: action dims relative to the state with action_mode=delta (7 joint targets).
    state_noise_std: std of Gaussian noise added, in training only, to the state the policy reads, in the
        state's raw units (rad on the joints); 0 = off (ours: a learnability-ladder lever against a policy
        that copies its joint state; the actions and their delta reference keep the measured state).
        Drawn from the sample's draw seed, so a resumed run sees the same noise.
    state_noise_dims: the first this many state dims get the noise (7: the joints, not the gripper).
    shear_norm: "shared" (one scale for the 2-channel shear map) | "per_channel" (datamodules.stats).
    tasks: task texts to train on (None = every task of the data set: one multi-task policy; one
        task = one policy per task, as a paper row may be read).
    stats_dir: where statistics the run computes are written (the run directory); None = memory only.
    """

    root: str
    cameras: list[str] = field(default_factory=lambda: ["front", "side", "wrist"])
    target_cameras: list[str] = field(default_factory=lambda: ["wrist"])
    image_size: int = 64
    tactile_size: int | None = None
    action_horizon: int = 10
    future_offsets: list[int] = field(default_factory=lambda: [3, 6, 9])
    batch_size: int = 8
    num_workers: int = 0
    val_fraction: float = 0.1
    split_seed: int = 0
    augment: bool = False
    seed: int = 0
    pin_memory: bool = False
    cache_mb: float = 512.0
    action_mode: str = "absolute"
    delta_joints: int = 7
    state_noise_std: float = 0.0
    state_noise_dims: int = 7
    shear_norm: str = "shared"
    tasks: list[str] | None = None
    stats_dir: str | None = None

    def __post_init__(self) -> None:
        if self.root is None or not str(self.root) or str(self.root) == "???":
            raise ValueError("data.root is not set: give the data set directory, e.g. data.root=DIR")
        self.root = str(self.root)
        self.cameras, self.target_cameras = list(self.cameras), list(self.target_cameras)
        self.future_offsets = [int(d) for d in self.future_offsets]
        if self.tactile_size is None:
            self.tactile_size = self.image_size
        self._check_names("cameras", self.cameras, allow_empty=False)
        self._check_names("target_cameras", self.target_cameras, allow_empty=True)
        for name in ("image_size", "tactile_size", "action_horizon", "batch_size"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"data.{name}={getattr(self, name)}; expected >= 1")
        if self.num_workers < 0:
            raise ValueError(f"data.num_workers={self.num_workers}; expected >= 0")
        if any(d < 1 for d in self.future_offsets) or len(set(self.future_offsets)) != len(self.future_offsets):
            raise ValueError(f"data.future_offsets={self.future_offsets}; expected distinct ints >= 1")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"data.val_fraction={self.val_fraction}; expected in [0, 1)")
        if self.cache_mb < 0:
            raise ValueError(f"data.cache_mb={self.cache_mb}; expected >= 0")
        for name, value, choices in (
            ("action_mode", self.action_mode, ACTION_MODES),
            ("shear_norm", self.shear_norm, sensors.SHEAR_NORMS),
        ):
            if value not in choices:
                raise ValueError(f"data.{name}={value!r}; expected one of {choices}")
        if self.delta_joints < 0:
            raise ValueError(f"data.delta_joints={self.delta_joints}; expected >= 0")
        if not math.isfinite(self.state_noise_std) or self.state_noise_std < 0 or self.state_noise_dims < 0:
            raise ValueError(
                f"data.state_noise_std={self.state_noise_std} must be finite and >= 0, "
                f"data.state_noise_dims={self.state_noise_dims} >= 0"
            )
        if self.tasks is not None:
            self.tasks = [str(t) for t in self.tasks]
            if not self.tasks or len(set(self.tasks)) != len(self.tasks):
                raise ValueError(f"data.tasks={self.tasks}; expected null or distinct task texts")

    @staticmethod
    def _check_names(name: str, values: list[str], allow_empty: bool) -> None:
        if not values and not allow_empty:
            raise ValueError(f"data.{name}={values}; expected at least one camera")
        if len(set(values)) != len(values) or not all(isinstance(v, str) and v for v in values):
            raise ValueError(f"data.{name}={values}; expected distinct non-empty names")

    @classmethod
    def build(cls, values: Mapping[str, Any]) -> TacAuraDataConfig:
        """From plain values; an unknown key is an error naming it (with a "did you mean")."""
        known = {f.name for f in fields(cls)}
        for key in values:
            if key not in known:
                hint = difflib.get_close_matches(key, known, n=1)
                raise ValueError(
                    f"data.{key}: unknown key"
                    + (f" (did you mean {hint[0]!r}?)" if hint else f"; known: {sorted(known)}")
                )
        return cls(**values)


def camera_key(name: str) -> str:
    return f"observation.images.{name}"


# ----------------------------------------------------------------------------- split
def split_episodes(
    episodes: int | Sequence[str] | Mapping[int, str], val_fraction: float, seed: int
) -> tuple[list[int], list[int]]:
    """Episode-level split, stratified by task: (train, val) sorted episode indices, disjoint.

    episodes: a count (one group), the task of each episode 0..N-1, or {episode index: task}.
    Each task's episodes are shuffled with one seeded stream (tasks in order of first appearance) and
    round(val_fraction * n) of them held out, at least one when val_fraction > 0 and the task has >= 2.
    """
    if isinstance(episodes, int):
        tasks = dict.fromkeys(range(episodes), "")
    elif isinstance(episodes, Mapping):
        tasks = dict(episodes)
    else:
        tasks = dict(enumerate(episodes))
    groups: dict[str, list[int]] = {}
    for ep, task in tasks.items():
        groups.setdefault(task, []).append(ep)
    rng = np.random.default_rng(seed)
    train, val = [], []
    for members in groups.values():
        perm = [members[i] for i in rng.permutation(len(members))]
        n_val = int(round(val_fraction * len(perm)))
        if val_fraction > 0 and len(perm) >= 2:
            n_val = min(max(n_val, 1), len(perm) - 1)
        val += perm[:n_val]
        train += perm[n_val:]
    return sorted(train), sorted(val)


# ----------------------------------------------------------------------------- dataset
class _EpisodeCache:
    """LRU of decoded episodes (dict of numpy arrays) bounded by a byte budget."""

    def __init__(self, budget_bytes: float) -> None:
        self.budget, self.used = budget_bytes, 0
        self.items: OrderedDict[int, tuple[dict, int]] = OrderedDict()

    def get(self, ep: int) -> dict | None:
        if ep in self.items:
            self.items.move_to_end(ep)
            return self.items[ep][0]
        return None

    def put(self, ep: int, arrays: dict) -> None:
        size = sum(a.nbytes for a in arrays.values())
        if size > self.budget:
            return
        while self.used + size > self.budget and self.items:
            _, (_, old) = self.items.popitem(last=False)
            self.used -= old
        self.items[ep] = (arrays, size)
        self.used += size


class TacAuraDataset(Dataset):
    """Frames of the chosen episodes -> τ samples through the processor. Items: int index, or (index, draw_seed)."""

    def __init__(
        self,
        reader: LeRobotDataset,
        episodes: Sequence[int],
        config: TacAuraDataConfig,
        processor: Processor,
        train: bool,
    ) -> None:
        self.reader, self.config, self.processor, self.train = reader, config, processor, train
        self.episodes = list(episodes)
        lengths = np.asarray([reader.episodes[e].length for e in self.episodes], dtype=np.int64)
        self._starts = np.concatenate([[0], np.cumsum(lengths)])  # (E + 1,)
        self.views = list(dict.fromkeys(config.cameras + config.target_cameras))
        self.augment_config = AugmentConfig()
        self._cache = _EpisodeCache(config.cache_mb * 1e6)
        # Whole-episode decoding only pays off when the decoded split fits the cache; otherwise
        # random frames would evict every episode before its reuse, so decode per sample.
        pixels = sum(
            int(np.prod(reader.features[camera_key(v)]["shape"]))
            for v in self.views
            if camera_key(v) in reader.features
        )
        self.decode_whole_episodes = pixels * int(lengths.sum()) <= config.cache_mb * 1e6

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_cache"] = _EpisodeCache(self.config.cache_mb * 1e6)  # workers start empty
        return state

    def __len__(self) -> int:
        return int(self._starts[-1])

    def locate(self, index: int) -> tuple[int, int]:
        """Dataset index -> (episode index, frame index t)."""
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} frames")
        pos = int(np.searchsorted(self._starts, index, side="right") - 1)
        return self.episodes[pos], int(index - self._starts[pos])

    # --------------------------------------------------------------- episode data
    def _episode(self, ep: int) -> dict[str, np.ndarray]:
        cached = self._cache.get(ep)
        if cached is not None:
            return cached
        keys = [STATE_KEY, ACTION_KEY, "task_index", *sensors.TACTILE_KEYS]
        keys += [k for k in PASSTHROUGH_KEYS.values() if k in self.reader.features]
        arrays = self.reader.episode_frames(ep, keys, validate=False)  # validated once, at setup
        if self.decode_whole_episodes:
            length = self.reader.episodes[ep].length
            for view in self.views:
                arrays[view] = self.reader.video_frames(ep, camera_key(view), np.arange(length))  # (T, H, W, 3)
        self._cache.put(ep, arrays)
        return arrays

    def _frames(self, ep: int, data: dict, view: str, idx: np.ndarray) -> np.ndarray:
        """uint8 (N, H, W, 3) frames of one view, from the cache or decoded by timestamp."""
        if view in data:
            return data[view][idx]
        return self.reader.video_frames(ep, camera_key(view), idx)

    # --------------------------------------------------------------- sample
    def __getitem__(self, item: Any) -> dict[str, Any]:
        index, draw_seed = item if isinstance(item, tuple) else (item, None)
        ep, t = self.locate(int(index))
        data = self._episode(ep)
        length = len(data[STATE_KEY])
        gen = torch.Generator().manual_seed(
            int(
                draw_seed
                if draw_seed is not None
                else np.random.SeedSequence([self.config.seed, int(index)]).generate_state(1)[0]
            )
        )
        horizon = t + np.arange(self.config.action_horizon)  # (H,)
        future = t + np.asarray(self.config.future_offsets)  # (K,)
        p = self.processor
        sample = {
            "images": {c: self._policy_image(ep, data, c, t, gen) for c in self.config.cameras},
            "image_masks": {c: torch.tensor(True) for c in self.config.cameras},
        }
        sample["current_target_images"], sample["future_images"] = {}, {}
        for view in self.config.target_cameras:
            frames = p.images(self._frames(ep, data, view, np.concatenate([[t], np.minimum(future, length - 1)])))
            sample["current_target_images"][view] = frames[0]  # (3, R, R)
            sample["future_images"][view] = frames[1:]  # (K, 3, R, R)
        sample["tactile"] = self._tactile(data, np.asarray([t]))[0]  # (S, C, Rt, Rt)
        sample["future_tactile"] = self._tactile(data, np.minimum(future, length - 1))  # (K, S, C, Rt, Rt)
        sample["future_is_pad"] = torch.from_numpy(future >= length)
        state = data[STATE_KEY][t]  # (S,) raw
        sample["state"] = p.state(self._noisy_state(state, gen))
        sample["actions"] = p.actions(data[ACTION_KEY][np.minimum(horizon, length - 1)], state)  # (H, A)
        sample["action_is_pad"] = torch.from_numpy(horizon >= length)
        for name, key in PASSTHROUGH_KEYS.items():
            if key in data:
                sample[name] = torch.from_numpy(np.array(data[key][t], dtype=np.float32))  # a copy: writable
        sample["task"] = p.task(self.reader.tasks[int(data["task_index"][t])])
        sample["episode_index"] = torch.tensor(ep, dtype=torch.int64)
        sample["frame_index"] = torch.tensor(t, dtype=torch.int64)
        return sample

    def _noisy_state(self, state: np.ndarray, gen: torch.Generator) -> np.ndarray:
        """(S,) raw state, plus N(0, state_noise_std^2) on its first state_noise_dims dims in training."""
        std, dims = self.config.state_noise_std, self.config.state_noise_dims
        if not (self.train and std > 0):
            return state
        if dims > len(state):
            raise ValueError(f"data.state_noise_dims={dims}: the data set's state has {len(state)} dims")
        noisy = np.array(state, dtype=np.float32)  # a copy: arrow buffers are read-only
        noisy[:dims] += std * torch.randn(dims, generator=gen).numpy()
        return noisy

    def _policy_image(self, ep: int, data: dict, cam: str, t: int, gen: torch.Generator) -> torch.Tensor:
        augment = None
        if self.train and self.config.augment:

            def augment(img: torch.Tensor) -> torch.Tensor:
                return augment_image(img, is_wrist_camera(cam), gen, self.augment_config)

        return self.processor.images(self._frames(ep, data, cam, np.asarray([t])), augment)[0]  # (3, R, R)

    def _tactile(self, data: dict, idx: np.ndarray) -> torch.Tensor:
        """raw float16 maps at frames idx -> (N, S, C, Rt, Rt) as the model sees them."""
        both = np.stack([data[k][idx] for k in sensors.TACTILE_KEYS], axis=1)  # (N, S, C, h, w)
        return self.processor.tactile(both.astype(np.float32))


# ----------------------------------------------------------------------------- data module
class TacAuraDataModule(L.LightningDataModule):
    """LightningDataModule of the τ sample.

    `TacAuraDataModule(root, **fields)` or `TacAuraDataModule(config=TacAuraDataConfig(...))`: the
    fields are `TacAuraDataConfig`'s (the one place they are declared and checked).
    `generator(root)`, when given, makes the data set at root or checks its cache (the embedded
    synthetic set: `datamodules.synthetic.ensure_dataset`; the simulator's:
    `tau.sim.collect.ensure_dataset`, both partially applied by the Hydra config); it runs in `prepare_data`.
    """

    def __init__(
        self,
        root: str | None = None,
        *,
        config: TacAuraDataConfig | None = None,
        generator: Callable[[Path], Any] | None = None,
        **fields: Any,
    ) -> None:
        super().__init__()
        if config is not None and (root is not None or fields):
            raise ValueError("TacAuraDataModule: give either config= or root and fields, not both")
        self.config = config if config is not None else TacAuraDataConfig.build({"root": root, **fields})
        self.generator = generator
        self.reader: LeRobotDataset | None = None
        self.processor: Processor | None = None
        self.train_dataset: TacAuraDataset | None = None
        self.val_dataset: TacAuraDataset | None = None
        self.train_episodes: list[int] = []
        self.val_episodes: list[int] = []
        self._stats: dict | None = None
        self._tau_stats: dict | None = None
        self._cbar: dict[int, float | None] = {}
        self._train_sampler: ResumableSampler | None = None

    # --------------------------------------------------------------- preparation
    def prepare_data(self) -> None:
        """Run the generator (if any). Statistics a data set lacks are computed in setup, never written here."""
        if self.generator is not None:
            self.generator(Path(self.config.root))

    def setup(self, stage: str | None = None) -> None:
        if self.reader is not None:
            return
        reader = LeRobotDataset(self.config.root)
        self._check_streams(reader)
        stats, tau, stats_files = self._load_stats(reader)
        train, val = self._split(reader)
        stats = self._normalization_stats(reader, stats)
        self.processor = self._build_processor(reader, stats, tau, stats_files[1])
        self._check_batch_size(reader, train)
        self._cbar = scan_episodes(
            reader, sorted(train + val), train, self.processor, self.config.future_offsets, (STATE_KEY, ACTION_KEY)
        )
        self.reader, self._stats, self._tau_stats = reader, stats, tau
        self.train_episodes, self.val_episodes = train, val
        self.train_dataset = TacAuraDataset(reader, train, self.config, self.processor, True)
        self.val_dataset = TacAuraDataset(reader, val, self.config, self.processor, False)

    def _check_streams(self, reader: LeRobotDataset) -> None:
        info = reader.root / "meta" / "info.json"
        available = sorted(k[len("observation.images.") :] for k in reader.camera_keys)
        for arg in ("cameras", "target_cameras"):
            for cam in getattr(self.config, arg):
                if camera_key(cam) not in reader.features or reader.features[camera_key(cam)]["dtype"] != "video":
                    raise CameraNotFoundError(
                        f"camera named in `{arg}` is not a video stream of the data set",
                        file=info,
                        key=camera_key(cam),
                        value=cam,
                        expected=available,
                    )
        for key in (STATE_KEY, ACTION_KEY, *sensors.TACTILE_KEYS):
            if key not in reader.features:
                raise MissingStreamError(
                    "the τ DataModule needs this stream", file=info, key=key, expected=sorted(reader.features)
                )
        unread = sorted(
            k for k in reader.features if k.startswith(sensors.FEATURE_PREFIX) and k not in sensors.TACTILE_KEYS
        )
        if unread:  # a sensor of the data set that the spec does not name would be left out silently
            raise SchemaError(
                "the data set has a tactile sensor that tau.sensors.SENSORS does not name (README 'Extending τ')",
                file=info,
                key=unread[0],
                value=unread,
                expected=list(sensors.TACTILE_KEYS),
            )

    # --------------------------------------------------------------- statistics
    def _load_stats(self, reader: LeRobotDataset) -> tuple[dict, dict, tuple[Path, Path]]:
        """(stats, tau_stats, their files): the data set's, validated; recomputed (with a message)
        into stats_dir when missing or outdated there, never written into the data set."""
        meta = reader.root / "meta"
        files = (meta / "stats.json", meta / "tau_stats.json")
        keys = [STATE_KEY, ACTION_KEY, *sensors.TACTILE_KEYS]
        problem = None
        if reader.stats is None or reader.tau_stats is None:
            missing = [f.name for f, s in zip(files, (reader.stats, reader.tau_stats)) if s is None]
            problem = f"{' and '.join(missing)} missing in {meta}"
        elif self.config.shear_norm == "shared" and "tactile_scale_shared_shear" not in reader.tau_stats:
            problem = (
                f"{files[1]} predates the shared shear scale (tau_stats version {reader.tau_stats.get('version')})"
            )
        if problem is None:
            check_stats(reader.stats, reader.features, keys, file=files[0])
            check_tau_stats(reader.tau_stats, reader.features, self.config.shear_norm, file=files[1])
            return reader.stats, reader.tau_stats, files
        return self._recompute_stats(reader, problem, keys)

    def _recompute_stats(self, reader: LeRobotDataset, problem: str, keys: list[str]):
        where = f"into {self.config.stats_dir}" if self.config.stats_dir else "in memory only (no data.stats_dir)"
        message = (
            f"{problem}: computing the statistics of {reader.num_episodes} episodes for this run, {where}; the data set "
            f"is left untouched (`python -m datamodules.stats {reader.root}` writes them there)"
        )
        log.warning(message)
        print(f"[data] {message}", file=sys.stderr)
        stats, tau = compute_stats(reader, StatsConfig())
        files = (Path("<computed>/stats.json"), Path("<computed>/tau_stats.json"))
        if self.config.stats_dir:
            files = write_stats(Path(self.config.stats_dir) / "data_stats", stats, tau)
        check_stats(stats, reader.features, keys, file=files[0])
        check_tau_stats(tau, reader.features, self.config.shear_norm, file=files[1])
        return stats, tau, files

    def _normalization_stats(self, reader: LeRobotDataset, stats: dict) -> dict:
        """stats.json, with the action entry replaced by the delta actions' stats under action_mode=delta."""
        if self.config.action_mode == "absolute":
            return stats
        mask = delta_mask(reader.features[ACTION_KEY]["shape"][0], self.config.delta_joints)
        delta = action_chunk_stats(reader, range(reader.num_episodes), self.config.action_horizon, mask)
        if self.config.stats_dir:
            from datamodules.format.io import write_json

            write_json(Path(self.config.stats_dir) / "data_stats" / "delta_action_stats.json", delta)
        return {**stats, ACTION_KEY: delta}

    def _build_processor(self, reader: LeRobotDataset, stats: dict, tau: dict, tau_file: Path) -> Processor:
        normalizer = Normalizer(stats)
        dims = {key: int(reader.features[key]["shape"][0]) for key in NORM_KEYS}
        for key in NORM_KEYS:
            normalizer.check_dim(key, dims[key], file=reader.root / "meta" / "stats.json")
        action_dim = dims[ACTION_KEY]
        return Processor(
            image_size=int(self.config.image_size),
            tactile_size=int(self.config.tactile_size),
            tactile_scale=tactile_scales(tau, self.config.shear_norm, tau_file),
            norm_stats=normalizer.to_dict(),
            action_mode=self.config.action_mode,
            delta_dims=delta_mask(action_dim, self.config.delta_joints) if self.config.action_mode == "delta" else None,
            shear_norm=self.config.shear_norm,
        )

    # --------------------------------------------------------------- episodes
    def _split(self, reader: LeRobotDataset) -> tuple[list[int], list[int]]:
        tasks = {e.index: e.task for e in reader.episodes}
        if self.config.tasks is not None:
            known = sorted(set(tasks.values()))
            for want in self.config.tasks:
                if want not in known:
                    hint = difflib.get_close_matches(want, known, n=1)
                    raise DataError(
                        "data.tasks names a task the data set does not have"
                        + (f" (did you mean {hint[0]!r}?)" if hint else ""),
                        file=reader.root / "meta" / "tasks.parquet",
                        key="data.tasks",
                        value=want,
                        expected=known,
                    )
            tasks = {e: t for e, t in tasks.items() if t in self.config.tasks}
        return split_episodes(tasks, self.config.val_fraction, self.config.split_seed)

    def _check_batch_size(self, reader: LeRobotDataset, train: list[int]) -> None:
        frames = sum(reader.episodes[e].length for e in train)
        if self.config.batch_size > frames:
            raise DataError(
                "data.batch_size is larger than the training split",
                file=reader.root,
                key="data.batch_size",
                value=self.config.batch_size,
                expected=f"<= {frames} (the frames of the {len(train)} training episodes)",
            )

    # --------------------------------------------------------------- exposed stats
    @property
    def normalizer(self) -> Normalizer:
        self._require_setup()
        return self.processor.normalizer

    @property
    def stats(self) -> dict:
        """The normalization statistics of this run (stats.json; delta actions' under action_mode=delta)."""
        self._require_setup()
        return self._stats

    @property
    def tau_stats(self) -> dict:
        """The τ statistics of this run: tau_stats.json, with `tactile_scale` = the scales this run divides
        by (data.shear_norm; the file's per-channel ones stay as `tactile_scale_per_channel`), and this
        run's c̄ (model resolution, training split): `cbar_per_offset[d - 1]` for each configured offset d
        (None elsewhere), `cbar_pooled` their mean."""
        self._require_setup()
        per = [self._cbar.get(d) for d in range(1, max(self.config.future_offsets) + 1)]
        valid = [v for v in self._cbar.values() if v is not None]
        return {
            **self._tau_stats,
            "tactile_scale": list(self.processor.tactile_scale),
            "tactile_scale_per_channel": self._tau_stats["tactile_scale"],
            "shear_norm": self.config.shear_norm,
            "cbar_per_offset": per,
            "cbar_pooled": float(np.mean(valid)) if valid else None,
            "cbar_maps": f"normalized, resized with padding to {self.config.tactile_size}x{self.config.tactile_size}",
            "cbar_episodes": "training split",
        }

    def cbar(self, offsets: Sequence[int] | None = None) -> list[float]:
        """c̄ per offset (default: the configured future_offsets) on the maps the model sees."""
        self._require_setup()
        out = []
        for d in self.config.future_offsets if offsets is None else offsets:
            value = self._cbar.get(int(d))
            if value is None:
                raise DataError(
                    "no c̄ for this offset (not in data.future_offsets, or no training episode longer than it)",
                    file=self.reader.root,
                    key="cbar",
                    value=d,
                    expected=f"one of {sorted(d for d, v in self._cbar.items() if v is not None)}",
                )
            out.append(float(value))
        return out

    def _require_setup(self) -> None:
        if self.processor is None:
            raise RuntimeError("TacAuraDataModule.setup() has not been called")

    # --------------------------------------------------------------- loaders
    def _loader(self, dataset: TacAuraDataset, sampler: Sampler | None) -> DataLoader:
        workers = self.config.num_workers
        return DataLoader(
            dataset,
            batch_size=self.config.batch_size,
            sampler=sampler,
            shuffle=False,
            num_workers=workers,
            pin_memory=self.config.pin_memory,
            worker_init_fn=_worker_init if workers else None,
        )

    def train_dataloader(self) -> DataLoader:
        self._require_setup()
        trainer = getattr(self, "trainer", None)
        rank, world = (trainer.global_rank, trainer.world_size) if trainer is not None else (0, 1)
        self._train_sampler = ResumableSampler(
            len(self.train_dataset), self.config.batch_size, self.config.seed, rank, world
        )
        if trainer is not None:  # resume: continue the sample stream where the checkpoint left it
            self._train_sampler.set_start_batch(int(trainer.global_step) * int(trainer.accumulate_grad_batches))
        return self._loader(self.train_dataset, self._train_sampler)

    def val_dataloader(self) -> DataLoader | list:
        """The validation loader, or [] (no validation) with data.val_fraction=0."""
        self._require_setup()
        return self._loader(self.val_dataset, None) if len(self.val_dataset) else []


def _worker_init(worker_id: int) -> None:
    """Each worker starts with its own (empty) file handles and cache, even under fork.

    The parent's decoders were closed right before the fork (`datamodules.video`), so dropping the
    inherited reader frees no decoder here. The worker also dies with its parent, so a parent killed
    mid-epoch (a test timeout, kill -9) leaves no orphan workers behind.
    """
    _die_with_parent()
    info = torch.utils.data.get_worker_info()
    if info is None or not isinstance(info.dataset, TacAuraDataset):
        return
    dataset = info.dataset
    dataset.reader = _fresh_reader(dataset.reader)
    dataset._cache = _EpisodeCache(dataset.config.cache_mb * 1e6)


def _die_with_parent() -> None:
    """Linux: SIGKILL this process when the thread that forked it exits (prctl PR_SET_PDEATHSIG)."""
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import multiprocessing
    import signal

    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL, 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
    parent = multiprocessing.parent_process()
    if parent is not None and os.getppid() != parent.pid:  # the parent died before prctl took effect
        os._exit(1)


def _fresh_reader(reader: LeRobotDataset) -> LeRobotDataset:
    fresh = LeRobotDataset.__new__(LeRobotDataset)
    fresh.__dict__.update(reader.__getstate__())
    return fresh
