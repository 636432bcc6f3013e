"""The env's tactile clock: the sensor and the stages run at the tactile rate whatever the command rate."""

import numpy as np
import pytest

from tau.sim.env import EnvConfig, TacAuraEnv


@pytest.mark.parametrize("control_hz", [10.0, 40.0, 100.0, 200.0])
def test_tactile_updates_at_its_rate_for_any_command_rate(control_hz):
    env = TacAuraEnv(EnvConfig(task="stamp_press", control_hz=control_hz, cameras=()))
    env.reset(0)
    updates = []
    update = env.tactile.update
    env.tactile.update = lambda m, d: (updates.append(env.physics_steps), update(m, d))[1]
    hold = env.last_cmd.copy()
    steps = int(round(0.5 * control_hz))  # 0.5 s of commands
    for _ in range(steps):
        env.step(hold)
    rate = env.cfg.tactile.rate_hz
    assert len(updates) == int(round(0.5 * rate))  # 20 frames at 40 Hz (none above 40 Hz before the fix)
    assert np.all(np.diff(updates) == env.tactile_every)


def test_advance_reports_each_tactile_frame():
    env = TacAuraEnv(EnvConfig(task="stamp_press", cameras=()))
    env.reset(0)
    frames = []
    env.advance(env.last_cmd.copy(), 3 * env.tactile_every + 1, on_tactile=lambda: frames.append(env.physics_steps))
    assert frames == [env.tactile_every, 2 * env.tactile_every, 3 * env.tactile_every]
