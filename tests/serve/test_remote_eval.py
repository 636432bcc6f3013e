"""`eval.py policy=remote url=...`: TacAura-Sim through the websocket client equals in-process evaluation."""

import numpy as np
import pytest

from tau.serve import client as client_mod
from tau.serve.client import LocalPolicy
from tau.sim import evaluate as ev

COMMON = dict(tasks="stamp_press", trials=2, videos=0, max_steps=50, seed=3)


def _outcomes(result: dict) -> list:
    return [(r["trial"], r["seed"], r["stages"], r["success"], r["steps"]) for r in result["trials"]]


@pytest.fixture
def recorded(monkeypatch):
    """Every chunk the sim-evaluation adapters return, per run."""
    log: dict[str, list[np.ndarray]] = {}
    current = {"run": None}
    original = client_mod._SimPolicy.predict_action

    def recording(self, obs):
        chunk = original(self, obs)
        log.setdefault(current["run"], []).append(chunk)
        return chunk

    monkeypatch.setattr(client_mod._SimPolicy, "predict_action", recording)
    return log, current


def test_remote_eval_equals_in_process_on_fixed_seeds(server, policy, tiny_ckpt, tmp_path, monkeypatch, recorded):
    log, current = recorded
    current["run"] = "remote"
    remote = ev.evaluate(ev.EvalConfig(policy="remote", url=server.url, workers=0, out=str(tmp_path / "r"), **COMMON))
    current["run"] = "local"
    monkeypatch.setattr(ev, "build_policy", lambda cfg: LocalPolicy(policy))  # the same adapter, no network
    local = ev.evaluate(ev.EvalConfig(policy="ckpt", ckpt=str(tiny_ckpt), workers=0, out=str(tmp_path / "l"), **COMMON))
    assert _outcomes(remote) == _outcomes(local)
    assert remote["per_task"] == local["per_task"]
    assert len(log["remote"]) == len(log["local"]) >= 2 * 50 // 5
    for a, b in zip(log["remote"], log["local"]):
        np.testing.assert_array_equal(a, b)  # the same chunks: the transport changes nothing
    assert remote["name"] == "remote"


def test_eval_remote_needs_a_url():
    with pytest.raises(ValueError, match="policy=remote needs url"):
        ev.EvalConfig(policy="remote")


@pytest.mark.slow
def test_remote_eval_in_worker_processes_equals_one_process(server, tmp_path):
    """Two spawned eval workers share the server; per-query noise seeds keep the trials identical."""
    one = ev.evaluate(ev.EvalConfig(policy="remote", url=server.url, workers=0, out=str(tmp_path / "a"), **COMMON))
    two = ev.evaluate(ev.EvalConfig(policy="remote", url=server.url, workers=2, out=str(tmp_path / "b"), **COMMON))
    assert _outcomes(one) == _outcomes(two)


def test_noise_scale_zero_gives_one_chunk_per_observation(tiny_ckpt, policy):
    """eval's noise_scale: 0 starts the flow from zero (the same chunk whatever the trial's seed);
    another scale multiplies the N(0, I) draw of a generator seeded by the trial."""
    from tests.serve.conftest import raw_obs

    obs = raw_obs(policy, seed=1, noise_seed=None)
    obs["task"] = obs.pop("prompt")  # the simulator's observation names it "task"
    chunks = []
    for seed in (0, 1):
        p = ev._CkptPolicy(str(tiny_ckpt), "cpu", noise_scale=0.0)
        p.bind(None, seed)
        chunks.append(p.predict_action(obs))
    np.testing.assert_array_equal(chunks[0], chunks[1])
    import torch

    half = ev._CkptPolicy(str(tiny_ckpt), "cpu", noise_scale=0.5)
    half.bind(None, 3)
    expected = 0.5 * torch.randn(half.policy.model.noise_shape(1), generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(half.noise(), expected)


def test_a_trials_sampled_chunks_repeat_run_after_run(tiny_ckpt, policy):
    """At the default scale the noise is the trial's seeded N(0, I): the same trial gives the same
    chunks in a new process state, another trial seed other chunks."""
    from tests.serve.conftest import raw_obs

    obs = raw_obs(policy, seed=1, noise_seed=None)
    obs["task"] = obs.pop("prompt")

    def chunks(seed):
        p = ev._CkptPolicy(str(tiny_ckpt), "cpu")
        p.bind(None, seed)
        return np.stack([p.predict_action(obs) for _ in range(2)])

    first = chunks(5)
    import torch

    torch.manual_seed(123)  # the global RNG does not enter
    np.testing.assert_array_equal(first, chunks(5))
    assert not np.array_equal(first, chunks(6))
    assert not np.array_equal(first[0], first[1])  # each query draws anew


@pytest.mark.parametrize(
    "kw", [dict(policy="expert", noise_scale=0.0), dict(policy="ckpt", ckpt="x", noise_scale=-1.0)]
)
def test_noise_scale_is_checked(kw):
    with pytest.raises(ValueError, match="noise_scale"):
        ev.EvalConfig(**kw)
