"""Teleoperation and recording: ``python -m tau.teleop.record key=value ...``.

    python -m tau.teleop.record robot=sim leader=keyboard task="insert the plug" out=RAW_DIR
    python -m tau.teleop.record robot=sim leader=scripted scene=usb_insertion episodes=3 out=RAW_DIR view=false
    python -m tau.teleop.record robot=franka franka_ip=172.16.0.2 leader=gello gello_calibration=cal.json \\
        realsense=front=SERIAL,side=SERIAL,wrist=SERIAL tactile_sdk=left=SERIAL,right=SERIAL \\
        task="insert the plug into the socket" out=RAW_DIR

The live page (http://127.0.0.1:8765/) shows the cameras, both tactile maps, the episode state,
the recorders' rates and drops, and has the controls; the terminal takes the same commands as
words or letters (s start, t stop, d discard, r re-record, e emergency stop, x release it,
q quit; quitting, or Ctrl-C, during a take discards it). ``episodes=N`` (scripted leader)
records N successful episodes and exits. The output
converts with ``python -m datamodules.convert --raw RAW_DIR --out DATASET``.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from tau.teleop.clock import now
from tau.teleop.safety import SafetyConfig
from tau.teleop.session import Session, SessionConfig

ROBOTS = ("sim", "franka")
TACTILE_FPS = 40.0  # DM-Tac sensors run at about 40 FPS (the paper's hardware)
LEADERS = ("keyboard", "spacemouse", "gello", "scripted")


@dataclass(frozen=True)
class RecordConfig:
    """Args:
    out: RAW_DIR; task: the task text (default in sim: the scene's instruction).
    robot: sim (TacAura-Sim's FR3, default) | franka (franky); leader: keyboard | spacemouse | gello | scripted.
    scene, seed, variant, image_size, cameras, camera_fps: the simulated scene and its cameras
        (take k is reset to seed + k).
    control_hz: leader -> follower rate (>= 100); joint_hz: the joint-state recorder's rate.
    episodes: with leader=scripted, record this many successful episodes and exit (0 = interactive).
    max_take_s: stop and save a take after this long (0 = never); tail_s: scripted takes go on this
        long after the task succeeded.
    deadman: auto (off for the scripted leader, hold otherwise) | hold | toggle | off. The enable
        control is on the live page only: view=false needs deadman=off (scripted leaders only).
    velocity_fraction, max_mismatch_rad: SafetyConfig.
    view, port: the live page (port 0 = any free port); it holds the enable control and the keyboard
        leader's keys, so the command line refuses view=false with the deadman on or leader=keyboard.
    gello_port, gello_calibration: the Dynamixel leader arm. franka_ip: the robot.
    realsense: camera=serial list; tactile_sdk: sensor=serial list (robot=franka).
    latency: stream=seconds list written to meta.json (e.g. cameras/front=0.03).
    tactile_dtype, estop_take: SessionConfig.
    """

    out: str = ""
    task: str = ""
    robot: str = "sim"
    leader: str = "keyboard"
    scene: str = "plug_insertion"
    seed: int = 0
    variant: str = "nominal"
    image_size: int = 128
    cameras: tuple[str, ...] = ("front", "side", "wrist")
    camera_fps: float = 15.0
    control_hz: float = 100.0
    joint_hz: float = 100.0
    episodes: int = 0
    max_take_s: float = 0.0
    tail_s: float = 0.5
    deadman: str = "auto"
    velocity_fraction: float = 0.5
    max_mismatch_rad: float = 0.25
    expert_noise: bool = True
    view: bool = True
    port: int = 8765
    terminal: bool = True
    gello_port: str = "/dev/ttyUSB0"
    gello_calibration: str = ""
    franka_ip: str = ""
    realsense: str = ""
    tactile_sdk: str = ""
    latency: str = ""
    tactile_dtype: str = "float16"
    estop_take: str = "discard"

    def __post_init__(self) -> None:
        if not self.out:
            raise ValueError("RecordConfig.out: give the raw recording directory (out=RAW_DIR)")
        if self.robot not in ROBOTS:
            raise ValueError(f"RecordConfig.robot={self.robot!r}; expected one of {ROBOTS}")
        if self.leader not in LEADERS:
            raise ValueError(f"RecordConfig.leader={self.leader!r}; expected one of {LEADERS}")
        if self.leader == "scripted" and self.robot != "sim":
            raise ValueError("RecordConfig.leader=scripted replays the simulator's expert: needs robot=sim")
        if self.episodes and self.leader != "scripted":
            raise ValueError("RecordConfig.episodes=N records unattended: needs leader=scripted")
        if self.control_hz < 100:
            raise ValueError(f"RecordConfig.control_hz={self.control_hz}; teleoperation needs >= 100 Hz")
        if self.robot == "sim" and (self.realsense or self.tactile_sdk):
            raise ValueError(
                "RecordConfig: robot=sim renders its own cameras and pads; realsense/tactile_sdk need robot=franka"
            )
        if self.robot == "franka" and not self.task:
            raise ValueError('RecordConfig.task: give the task text (task="insert the plug into the socket")')
        for field_name in ("realsense", "tactile_sdk", "latency"):
            parse_pairs(getattr(self, field_name), field_name)

    @property
    def deadman_mode(self) -> str:
        if self.deadman != "auto":
            return self.deadman
        return "off" if self.leader == "scripted" else "hold"


def parse_pairs(text: str, what: str) -> dict[str, str]:
    """'a=1,b=2' -> {'a': '1', 'b': '2'} (names must be unique)."""
    out = {}
    for item in filter(None, text.split(",")):
        key, sep, value = item.partition("=")
        if not sep or not key or not value or key in out:
            raise ValueError(f"RecordConfig.{what}={text!r}: expected name=value pairs separated by commas")
        out[key] = value
    return out


def check_operator_controls(cfg: RecordConfig) -> None:
    """The command line's operator needs a way to move the robot: the enable (deadman) control and the
    keyboard leader's keys exist only on the live page, so view=false with either is refused at start
    (a program that builds the session itself calls `Session.enable` / `KeyboardTwist.set_keys`)."""
    if cfg.view:
        return
    if cfg.deadman_mode != "off":
        raise ValueError(
            f"view=false leaves no enable control (deadman={cfg.deadman_mode} is held on the live page only), "
            "so the robot could never move: use view=true, or deadman=off (scripted leaders only)"
        )
    if cfg.leader == "keyboard":
        raise ValueError("view=false leaves leader=keyboard no keys (they are read on the live page): use view=true")


# ------------------------------------------------------------------------------------ building
def build_follower(cfg: RecordConfig):
    if cfg.robot == "sim":
        from tau.teleop.devices.sim import SimFollower

        return SimFollower(cfg.scene, cfg.control_hz, cfg.image_size, cfg.cameras, cfg.camera_fps, variant=cfg.variant)
    from tau.teleop.devices.franka import FrankaConfig, FrankaFollower

    return FrankaFollower(FrankaConfig(ip=cfg.franka_ip), cfg.control_hz)


def build_sensors(cfg: RecordConfig) -> tuple[list, list]:
    """Hardware sensor sources (robot=franka) and their tactile samplers (for re-baselining)."""
    from tau.teleop.devices.realsense import RealSenseCamera
    from tau.teleop.devices.tactile_sdk import VisionTactileSampler
    from tau.teleop.streams import PolledSource

    sources = [
        RealSenseCamera(name, serial, fps=round(cfg.camera_fps))
        for name, serial in parse_pairs(cfg.realsense, "realsense").items()
    ]
    samplers = {
        name: VisionTactileSampler(serial) for name, serial in parse_pairs(cfg.tactile_sdk, "tactile_sdk").items()
    }
    sources += [PolledSource(f"tactile/{name}", "tactile", TACTILE_FPS, s) for name, s in samplers.items()]
    return sources, list(samplers.values())


def build_leader(cfg: RecordConfig, follower):
    if cfg.leader == "scripted":
        from tau.teleop.leaders.scripted import ScriptedLeader

        return ScriptedLeader(follower, noise=cfg.expert_noise), None
    if cfg.leader == "gello":
        from tau.teleop.leaders.gello import DynamixelBus, GelloCalibration, GelloConfig, GelloLeader

        if not cfg.gello_calibration:
            raise ValueError("leader=gello needs gello_calibration=PATH (python -m tau.teleop.leaders.gello)")
        gcfg = GelloConfig(port=cfg.gello_port, calibration=cfg.gello_calibration)
        calibration = GelloCalibration.load(gcfg.calibration)
        return GelloLeader(DynamixelBus(gcfg.port, gcfg.ids, gcfg.baudrate), calibration, gcfg), None
    from tau.teleop.leaders.cartesian import CartesianLeader, KeyboardTwist, SpaceMouseTwist, arm_model

    model = follower.env.model if cfg.robot == "sim" else arm_model()
    twist = KeyboardTwist() if cfg.leader == "keyboard" else SpaceMouseTwist()
    return CartesianLeader(model, twist), twist if cfg.leader == "keyboard" else None


def build_session(cfg: RecordConfig, drop_frames: dict | None = None) -> tuple[Session, object, list]:
    """(session, keyboard input or None, tactile samplers); ``drop_frames``: Session's fault injection."""
    follower = build_follower(cfg)
    hw_sources, samplers = build_sensors(cfg) if cfg.robot == "franka" else ([], [])
    leader, keyboard = build_leader(cfg, follower)
    task = cfg.task or follower.instruction
    reset = None
    if cfg.robot == "sim":

        def reset(k: int) -> None:
            follower.reset_scene(cfg.seed + k)
            if hasattr(leader, "reset"):
                leader.reset(cfg.seed + k)

    latency = {k: float(v) for k, v in parse_pairs(cfg.latency, "latency").items()}
    scfg = SessionConfig(
        out=Path(cfg.out),
        task=task,
        control_hz=cfg.control_hz,
        joint_hz=cfg.joint_hz,
        safety=SafetyConfig(cfg.velocity_fraction, max_mismatch_rad=cfg.max_mismatch_rad, deadman=cfg.deadman_mode),
        max_take_s=cfg.max_take_s,
        latency_s=latency,
        tactile_dtype=cfg.tactile_dtype,
        estop_take=cfg.estop_take,
    )
    return Session(scfg, follower, leader, hw_sources, reset, drop_frames), keyboard, samplers


# ------------------------------------------------------------------------------------ running
def record_scripted(session: Session, episodes: int, tail_s: float = 0.5, timeout_s: float = 60.0) -> list[str]:
    """Unattended takes with the scripted leader until ``episodes`` successful ones are saved.

    A take is saved ``tail_s`` after the task's last stage is reached; a take whose expert finishes
    or times out without success is discarded (the next take gets the next seed)."""
    saved, attempts = [], 0
    while len(saved) < episodes:
        if attempts >= 3 * episodes + 5:
            raise RuntimeError(f"the scripted leader succeeded {len(saved)} times in {attempts} takes")
        attempts += 1
        reply = session.start_episode()
        if not reply["ok"]:
            raise RuntimeError(reply["message"])
        name, t0, t_success = session.take.name, now(), None
        while now() - t0 < timeout_s:
            time.sleep(0.02)
            if t_success is None and session.follower.stages[2]:
                t_success = now()
            if (t_success is not None and now() - t_success >= tail_s) or session.leader.done:
                break
        if t_success is not None and session.stop_episode(reason="scripted success")["ok"]:
            saved.append(name)
            print(session.message)
        else:
            session.discard_episode("scripted take without success")
            print(session.message)
    return saved


COMMANDS = {
    "s": "start", "start": "start", "t": "stop", "stop": "stop", "d": "discard", "discard": "discard",
    "r": "rerecord", "rerecord": "rerecord", "e": "estop", "estop": "estop", "x": "reset_estop", "release": "reset_estop",
}  # fmt: skip


def terminal_loop(session: Session, done: threading.Event) -> None:
    """Line commands from stdin (see the module docstring); q or EOF quits."""
    actions = {
        "start": session.start_episode, "stop": session.stop_episode, "discard": session.discard_episode,
        "rerecord": session.rerecord, "estop": session.estop, "reset_estop": session.reset_estop,
    }  # fmt: skip
    for line in sys.stdin:
        word = line.strip().lower()
        if word in ("q", "quit", "exit"):
            break
        if word in COMMANDS:
            print(actions[COMMANDS[word]]()["message"])
        elif word:
            print(f"unknown command {word!r}: s t d r e x q")
    done.set()


def interrupt(signum, frame) -> None:
    raise KeyboardInterrupt  # SIGTERM ends the session like Ctrl-C: the take is discarded, the lock released


def main(argv: list[str] | None = None) -> int:
    from tau.sim.cli import parse_kv
    from tau.sim.gl import use_headless_gl

    use_headless_gl()  # the sim follower renders; before mujoco's first import
    from tau.teleop.leaders.gello import CalibrationError
    from tau.teleop.optional import DeviceError, MissingDependencyError
    from tau.teleop.session import SessionError

    try:
        cfg = parse_kv(RecordConfig, sys.argv[1:] if argv is None else argv)
        check_operator_controls(cfg)
        session, keyboard, samplers = build_session(cfg)
    except (ValueError, MissingDependencyError, DeviceError, SessionError, CalibrationError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, interrupt)
    live = None
    try:
        session.start()
        if cfg.view:
            from tau.teleop.live import LiveServer

            rebaseline = None
            if samplers:

                def rebaseline() -> dict:
                    for s in samplers:
                        s.rebaseline()
                    return {"ok": True, "message": "tactile sensors re-baselined (nothing may touch the gels)"}

            live = LiveServer(session, cfg.port, keyboard, rebaseline).start()
            print(f"live view: {live.url}")
        print(f"recording into {session.out}; task: {session.cfg.task!r}; {session.message}")
        if cfg.episodes:
            record_scripted(session, cfg.episodes, cfg.tail_s)
        else:
            done = threading.Event()
            if cfg.terminal:
                threading.Thread(target=terminal_loop, args=(session, done), daemon=True).start()
            print("commands: s start, t stop (save), d discard, r re-record, e emergency stop, x release, q quit")
            while not done.wait(0.5):
                pass
    except KeyboardInterrupt:
        print("interrupted")
    finally:
        if live is not None:
            live.close()
        session.close()
    print(f"saved {len(session.committed)} episodes in {session.out}: {session.committed}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
