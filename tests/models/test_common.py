"""Every baseline: exact save/load through safetensors, the seam attributes, one closed-loop trial;
the router monitor; the VQ-VAE tokenizer trained from a data set on disk."""

import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

from callbacks.router_monitor import RouterMonitor, router_summary
from datamodules.stats import Normalizer, normalize_tactile
from datamodules.testing import write_tiny_dataset
from datamodules.transforms import resize_with_pad, to_signed, uint8_to_float
from tau.models.trex import vqvae
from tests.models.conftest import MODELS, build, noise_time

TAU_KEYS = {
    "images", "image_masks", "tactile", "state", "task", "actions", "action_is_pad",
    "future_images", "current_target_images", "future_tactile", "future_is_pad", "episode_index", "frame_index",
}  # fmt: skip


@pytest.mark.parametrize("kind", sorted(MODELS))
def test_save_load_round_trip_is_exact(kind, batch, tmp_path):
    model = build(kind, seed=0)
    model.train()
    model.compute_loss(batch)["total"].backward()  # touch BatchNorm running stats etc. before saving
    model.eval()
    path = tmp_path / "model.safetensors"
    save_file({k: v.contiguous() for k, v in model.state_dict().items()}, str(path))
    other = build(kind, seed=1)
    other.load_state_dict(load_file(str(path)), strict=True)
    other.eval()
    for k, v in model.state_dict().items():
        assert torch.equal(v, other.state_dict()[k]), k
    noise, _ = noise_time(model)
    assert torch.equal(model.predict_action(batch, noise=noise), other.predict_action(batch, noise=noise))


@pytest.mark.parametrize("kind", sorted(MODELS))
def test_seam_attributes(kind, batch):
    model = build(kind)
    assert set(model.batch_keys) <= TAU_KEYS
    reduced = {k: batch[k] for k in model.batch_keys}  # the model reads nothing else
    assert torch.isfinite(model.compute_loss(reduced)["total"])
    assert model.config.num_steps == (20 if kind == "forceflow" else 10)
    inference = build(kind, training=False)
    assert set(inference.state_dict()) == set(model.inference_state_dict())


class _Policy:
    """A model on raw simulator observations (the processor of tau.policy, in memory)."""

    action_horizon, cameras = 10, ("front", "side", "wrist")

    def __init__(self, model, size: int = 64) -> None:
        stats = {"q01": [-3.0] * 7 + [0.0], "q99": [3.0] * 7 + [0.08]}
        self.model, self.size = model.eval(), size
        self.norm = Normalizer({"observation.state": stats, "action": stats})

    def bind(self, env, seed: int) -> None:
        pass

    def predict_action(self, obs: dict) -> np.ndarray:
        img = {
            c: to_signed(resize_with_pad(uint8_to_float(torch.from_numpy(obs["images"][c].copy())), self.size))
            for c in self.cameras
        }
        maps = torch.from_numpy(np.stack([obs["tactile"][s] for s in ("left", "right")]))
        batch = {
            "images": {c: v[None] for c, v in img.items()},
            "image_masks": {c: torch.ones(1, dtype=torch.bool) for c in self.cameras},
            "tactile": resize_with_pad(normalize_tactile(maps, [50.0, 10.0, 10.0]), self.size)[None],
            "state": self.norm.normalize("observation.state", torch.from_numpy(obs["state"]))[None],
            "task": [obs["task"]],
        }
        return self.norm.unnormalize("action", self.model.predict_action(batch)[0]).numpy()


@pytest.mark.parametrize("kind", sorted(MODELS))
def test_one_closed_loop_trial_runs(kind):
    from tau.sim.env import EnvConfig, TacAuraEnv
    from tau.sim.evaluate import ChunkExecutor, run_trial

    env = TacAuraEnv(EnvConfig(task="stamp_press", image_size=64, max_steps=6))
    try:
        record, _ = run_trial(env, _Policy(build(kind)), seed=0, executor=ChunkExecutor(replan_steps=5))
    finally:
        env.close()
    assert record["steps"] == 6 and len(record["stages"]) == 3


def test_router_monitor_logs_the_router_scalars(batch):
    out = build("forcevla").compute_loss(batch)
    metrics = router_summary({"loss": out["total"], "diag": out})
    assert set(metrics) == {f"router/{k}" for k in out["router"]} and len(metrics) == 4 + 6
    assert router_summary({"loss": out["total"], "diag": {"il_per_sample": out["il_per_sample"]}}) == {}
    logged = {}

    class _Module:
        def log_dict(self, m, **kw):
            logged.update(m)

    class _Trainer:
        global_step = 20

    RouterMonitor(every_n_steps=10).on_train_batch_end(_Trainer(), _Module(), {"diag": out}, batch, 0)
    assert logged == metrics
    with pytest.raises(ValueError, match="every_n_steps"):
        RouterMonitor(every_n_steps=0)


def test_vqvae_cli_trains_on_the_data_sets_windows(tmp_path):
    root = write_tiny_dataset(tmp_path / "ds")
    windows = vqvae.dataset_windows(root, window=4, image_size=16)
    assert windows.shape == (2 * (12 + 9 + 15 + 10), 4, 6)
    assert torch.equal(windows[0, 0], windows[0, 3])  # the first frame repeats before the episode start
    path = vqvae.main(["--data", str(root), "--out", str(tmp_path / "vq.safetensors"), "--window", "4",
                       "--image-size", "16", "--steps", "20", "--codebook-size", "8"])  # fmt: skip
    loaded = vqvae.load_vqvae(path)
    assert loaded.cfg.window == 4 and loaded.cfg.codebook_size == 8
    with pytest.raises(FileNotFoundError, match="does not exist"):
        vqvae.load_vqvae(tmp_path / "none.safetensors")


def test_table1_rows_name_existing_experiments_and_the_papers_numbers():
    from tau.models.table1 import TABLE1, TASKS
    from tests.framework.conftest import EXPERIMENTS

    assert list(TABLE1) == ["pi0", "pi05", "forcevla", "forceflow", "trex", "tau_wrist", "tau_front", "tau_dual"]
    for row in TABLE1.values():
        assert set(row.paper) == set(TASKS)
        assert row.experiment in EXPERIMENTS and row.overrides == (f"experiment={row.experiment}",)
    assert TABLE1["tau_wrist"].paper_avg == 71.25 and TABLE1["forcevla"].paper["stamp_press"] == (100, 100, 70)
