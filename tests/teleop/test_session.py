"""Teleoperation sessions on the simulated FR3: episodes, atomic writes, drops, conversion, safety."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from datamodules import convert as C
from datamodules.errors import EmptyEpisodeError
from datamodules.format import LeRobotDataset
from datamodules.raw import RawEpisode
from tau.sim import robot
from tau.teleop.leaders.base import Leader
from tau.teleop.record import RecordConfig, build_session
from tau.teleop.safety import SafetyConfig
from tau.teleop.session import Session, SessionConfig, SessionError
from tests.convert.rawgen import brute_force_alignment
from tests.teleop.fakes import ArmLeader, FakeFollower

SMALL = dict(image_size=32, view=False)  # 32 px cameras keep the default tier fast
DROP_WINDOW = (0.6, 1.1)  # s after the take start: cameras/front delivers nothing


def wait_for(cond, timeout=5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return False


@pytest.fixture(scope="module")
def scripted(tmp_path_factory):
    """One scripted sim session: a take with an injected camera outage, a discarded take, a
    re-recorded one, a too-short one and one ended by the emergency stop."""
    out = tmp_path_factory.mktemp("teleop") / "raw"
    window: dict[str, float] = {}

    def drop(frame) -> bool:
        return bool(window) and window["a"] <= frame.t < window["b"]

    session, _, _ = build_session(
        RecordConfig(out=str(out), leader="scripted", **SMALL), drop_frames={"cameras/front": drop}
    )
    log = {}
    with session:
        assert session.start_episode()["ok"]
        window.update(a=session.take_t0 + DROP_WINDOW[0], b=session.take_t0 + DROP_WINDOW[1])
        time.sleep(2.0)
        log["stop0"] = session.stop_episode()
        window.clear()
        log["injected"] = session.recorders["cameras/front"].source.injected

        session.start_episode()
        time.sleep(0.6)
        log["discard"] = session.discard_episode()
        log["after_discard"] = sorted(p.name for p in out.iterdir())

        session.start_episode()
        time.sleep(0.3)
        log["rerecord"] = session.rerecord()
        time.sleep(1.2)
        log["stop1"] = session.stop_episode()

        session.start_episode()
        log["short"] = session.stop_episode()

        session.start_episode()
        time.sleep(0.6)
        log["estop"] = session.estop()
        log["start_in_estop"] = session.start_episode()
        session.reset_estop()
        log["status"] = session.status()
    log["after_close"] = sorted(p.name for p in out.iterdir())
    return out, log


def test_controls_commit_discard_rerecord_and_leave_nothing_else(scripted):
    out, log = scripted
    assert log["stop0"]["ok"] and "episode_0000" in log["stop0"]["message"]
    assert log["discard"]["ok"] and log["after_discard"] == [".tau_record.lock", "episode_0000"]
    assert log["rerecord"]["ok"] and log["stop1"]["ok"] and "episode_0001" in log["stop1"]["message"]
    assert not log["short"]["ok"] and "shorter than" in log["short"]["message"]
    assert "discarded" in log["estop"]["message"] and not log["start_in_estop"]["ok"]
    assert log["after_close"] == ["episode_0000", "episode_0001"]  # no temp take, no lock file
    assert log["status"]["episodes_saved"] == 2 and log["status"]["takes_discarded"] == 4
    rec = json.loads((out / "episode_0001" / "recording.json").read_text())
    assert rec["scene_seed"] == 3 and rec["leader"] == "ScriptedLeader"  # every take gets the next seed


def test_episode_files_follow_the_raw_format_with_increasing_host_timestamps(scripted):
    out, _ = scripted
    raw = RawEpisode(out / "episode_0000")
    assert raw.meta.cameras == ("front", "side", "wrist") and raw.meta.tactile == ("left", "right")
    assert raw.meta.task == "insert the plug into the socket"
    rec = json.loads((out / "episode_0000" / "recording.json").read_text())
    t0, t1 = rec["host_t_start"], rec["host_t_stop"]
    for stream in raw.meta.stream_names:
        ts = raw.timestamps(stream)  # validates: finite, strictly increasing
        assert t0 <= ts[0] and ts[-1] <= t1, stream  # nothing outside the take
        assert rec["streams"][stream]["frames"] == len(ts)
        nominal = rec["streams"][stream]["nominal_hz"]
        if stream != "cameras/front":  # loose: a loaded 2-core machine; benchmarks/teleop_rates.py measures
            assert rec["streams"][stream]["rate_hz"] > 0.5 * nominal, (stream, rec["streams"][stream])
    assert raw.joints("robot/joint_state").shape[1] == 8 and raw.tactile("left").dtype == np.float16
    assert raw.camera_shape("wrist")[1:] == (32, 32)
    assert rec["control"]["rate_hz"] > 50


def test_injected_camera_drops_are_counted_and_the_converter_reports_them(scripted, tmp_path):
    out, log = scripted
    rec = json.loads((out / "episode_0000" / "recording.json").read_text())
    front = rec["streams"]["cameras/front"]
    assert log["injected"] >= 6 and front["drops"] >= log["injected"]  # 0.5 s at 15 FPS
    assert front["max_interval_s"] > DROP_WINDOW[1] - DROP_WINDOW[0]

    # the converter counts the outage as gap steps of that stream, exactly where the timestamps say
    report = C.convert(C.ConvertConfig(raw_dir=out, out_dir=tmp_path / "ds", max_gap_fraction=1.0, progress=False))
    ep = report.episodes[0]
    raw = RawEpisode(out / "episode_0000")
    events = {s: raw.event_times(s) for s in raw.meta.stream_names}
    _, _, gaps = brute_force_alignment(events, fps=10)
    assert ep.gaps == gaps and ep.gaps["cameras/front"] >= 3 and ep.frames_in["cameras/front"] == front["frames"]

    # at the default threshold (5 % gap steps) the episode is rejected and the reason names the stream
    alone = tmp_path / "alone"
    alone.mkdir()
    (alone / "episode_0000").symlink_to(out / "episode_0000")
    with pytest.raises(EmptyEpisodeError, match=r"episode_0000: rejected \(stream 'cameras/front'"):
        C.convert(C.ConvertConfig(raw_dir=alone, out_dir=tmp_path / "strict", progress=False))


def test_recording_converts_unchanged_into_a_tau_dataset(scripted, tmp_path):
    out, _ = scripted
    # max_gap_fraction=1: on a loaded 2-core machine a late control tick is a joint-stream gap step
    C.convert(C.ConvertConfig(raw_dir=out, out_dir=tmp_path / "ds", max_gap_fraction=1.0, progress=False))
    ds = LeRobotDataset(tmp_path / "ds")
    assert ds.num_episodes == 2
    frames = ds.episode_frames(1)
    assert frames["observation.images.front"].shape[1:] == (32, 32, 3)
    assert frames["observation.tactile.left"].shape[1:] == (3, 24, 32)
    # the action is the commanded joints, inside the FR3 limits; the state follows it
    action, state = frames["action"], frames["observation.state"]
    assert np.all(action[:, :7] >= robot.JOINT_MIN) and np.all(action[:, :7] <= robot.JOINT_MAX)
    assert np.abs(action[:, :7] - state[:, :7]).max() < 0.1
    assert ds.episodes[1].task == "insert the plug into the socket"


# ------------------------------------------------------------------------ output directory rules
def fake_session(out: Path, **kw) -> Session:
    cfg = SessionConfig(out=out, task="t", safety=SafetyConfig(deadman="off"), **kw)
    return Session(cfg, FakeFollower(np.r_[robot.READY_Q, 0.04]), ArmLeader(np.r_[robot.READY_Q, 0.04]))


def test_existing_episodes_are_never_touched_and_one_session_per_directory(tmp_path):
    (tmp_path / "episode_0003").mkdir(parents=True)
    (tmp_path / "episode_0003" / "mine.txt").write_text("keep")
    (tmp_path / "notes").mkdir()
    first = fake_session(tmp_path)
    try:
        assert first.next_index == 4
        with pytest.raises(SessionError, match="another recording session"):
            fake_session(tmp_path)
    finally:
        first.close()
    assert (tmp_path / "episode_0003" / "mine.txt").read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode_0003", "notes"]
    (tmp_path / "file").write_text("x")
    with pytest.raises(SessionError, match="not a directory"):
        fake_session(tmp_path / "file")


def test_a_take_never_records_into_an_episode_directory_that_appeared_during_the_session(tmp_path):
    session = fake_session(tmp_path)
    with session:
        (tmp_path / "episode_0000").mkdir()  # copied in from an earlier session while this one runs
        (tmp_path / "episode_0000" / "meta.json").write_text("{}")
        reply = session.start_episode()
        assert reply["ok"] and "episode_0001" in reply["message"]
        time.sleep(0.7)
        assert "saved episode_0001" in session.stop_episode()["message"]
    assert (tmp_path / "episode_0000" / "meta.json").read_text() == "{}"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["episode_0000", "episode_0001"]


def test_estop_take_keep_saves_the_stopped_take(tmp_path):
    session = fake_session(tmp_path, estop_take="keep")
    with session:
        assert session.start_episode()["ok"]
        time.sleep(0.7)
        reply = session.estop()
    assert "saved episode_0000" in reply["message"]
    rec = json.loads((tmp_path / "episode_0000" / "recording.json").read_text())
    assert rec["ended_by"] == "emergency stop" and rec["streams"]["robot/joint_state"]["frames"] > 10
    assert RawEpisode(tmp_path / "episode_0000").joints("robot/leader_joints").shape[1] == 8


# ------------------------------------------------------------------------ safety on the sim follower
class JumpLeader(Leader):
    """A faulty physical leader: its target jumps 1 rad away on joint 1 once armed."""

    def __init__(self) -> None:
        self.q = np.r_[robot.READY_Q, 0.08]

    def read(self):
        return self.q.copy()


def hold_enable(session, seconds: float) -> None:
    for _ in range(int(seconds / 0.01)):
        session.enable(True)
        time.sleep(0.01)


def test_sim_follower_mismatch_velocity_clamp_estop_and_deadman(tmp_path):
    session, _, _ = build_session(
        RecordConfig(out=str(tmp_path / "raw"), leader="keyboard", cameras=("wrist",), **SMALL)
    )
    follower = session.follower
    leader = JumpLeader()
    session.leader = session.control.leader = leader
    with session:
        q0 = follower.joint_state()[1]
        leader.q = np.r_[q0[:7], 0.08]
        leader.q[0] += 1.0
        time.sleep(0.3)
        assert "press and hold enable" in session.control.message
        hold_enable(session, 0.3)
        assert not session.control.engaged and "leader joint 1 is 1.00 rad" in session.control.message
        assert abs(follower.joint_state()[1][0] - q0[0]) < 2e-3  # refused: the robot did not move

        leader.q[0] = q0[0]  # posed like the robot: engages; then the target jumps by 1 rad
        hold_enable(session, 0.2)
        assert session.control.engaged
        leader.q[0] += 1.0
        hold_enable(session, 0.1)
        t_a, qa = follower.joint_state()
        hold_enable(session, 0.3)
        t_b, qb = follower.joint_state()
        speed = abs(qb[0] - qa[0]) / (t_b - t_a)
        limit = session.safety.cfg.velocity_fraction * robot.JOINT_VEL_MAX[0]
        assert 0.3 * limit < speed < 1.15 * limit  # moving, never faster than the clamp
        assert session.safety.counts.velocity > 0

        session.estop("test")
        assert wait_for(lambda: not session.control.engaged)
        target = session.control.hold_q.copy()  # the position measured at the e-stop tick
        hold_enable(session, 0.3)  # the operator still holds enable; the leader still points away
        sent = session.recorders["robot/leader_joints"].latest.value  # the command of the latest tick
        np.testing.assert_allclose(sent, target, atol=1e-6)
        held = follower.joint_state()[1]
        np.testing.assert_allclose(held[:7], target[:7], atol=5e-3)  # the arm stopped there (PD overshoot settled)
        hold_enable(session, 0.3)
        np.testing.assert_allclose(follower.joint_state()[1][:7], held[:7], atol=1e-3)
        session.reset_estop()
        hold_enable(session, 0.2)
        assert not session.control.engaged  # the enable must be released once after an e-stop
        session.enable(False)
        time.sleep(0.4)
        np.testing.assert_allclose(follower.joint_state()[1][:7], held[:7], atol=1e-3)


def test_keyboard_leader_moves_the_tcp_through_ik(tmp_path):
    session, keyboard, _ = build_session(
        RecordConfig(out=str(tmp_path / "raw"), leader="keyboard", cameras=("wrist",), **SMALL)
    )
    env = session.follower.env
    with session:
        z0 = env.data.site_xpos[env.model.site("tcp").id][2]
        for _ in range(80):  # hold enable and "q" (+z) for 0.8 s
            keyboard.set_keys(["q"])
            hold_enable(session, 0.01)
        keyboard.set_keys([])
        time.sleep(0.3)
        z1 = env.data.site_xpos[env.model.site("tcp").id][2]
        assert session.control.error is None
    assert 0.03 < z1 - z0 < 0.12  # 0.1 m/s for 0.8 s, the arm lagging a little
