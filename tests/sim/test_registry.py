"""The task registry: a toy task registered from inside a test is collected and evaluated like the
paper's four; instructions are written once; the registry imports no simulator; no import loops."""

import ast
import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from tau.sim.experts import Expert
from tau.sim.registry import TASK_NAMES, TaskSpec, get_task, parse_tasks, register_task, registered, task_names
from tau.sim.scene import SceneParts
from tau.sim.tasks.base import Task, yaw_quat

SIM = Path(__file__).resolve().parents[2] / "tau" / "sim"
LIFT = 0.05  # m


class LiftBlock(Task):
    """Toy task: pick a block (its own grip fin) and hold it LIFT above the table for 0.5 s."""

    object_body = "block"
    trace_hz = {"height_mm": 10}  # noqa: RUF012 (a plain class constant, as in the task modules)
    half = (0.004, 0.009, 0.02)

    def scene_parts(self) -> SceneParts:
        hx, hy, hz = self.half
        return SceneParts(
            worldbody=f'<body name="block" pos="0.5 0 0"><freejoint/><geom name="block_g" type="box" '
            f'size="{hx} {hy} {hz}" pos="0 0 {hz}" rgba="0.9 0.5 0.1 1" density="600" friction="1 0.01 0.001"/></body>'
        )

    def reset(self, data, rng) -> None:
        super().reset(data, rng)
        xy = [self.place(rng, 0.45, 0.55), self.place(rng, -0.1, 0.1)]
        self.set_free_pose(data, [*xy, 0.0], yaw_quat(self.place(rng, -0.3, 0.3)))
        self.held_up_s = 0.0
        self.latent = {}

    def tick(self, data, dt, rng) -> None:
        z = self.obj_pose(data)[0][2]
        self.held_up_s = self.held_up_s + dt if self.held(data) and z > LIFT else 0.0
        self.log("height_mm", 1e3 * z)

    def stage_conditions(self, data):
        z = self.obj_pose(data)[0][2]
        grasp = self.held(data) and z > 0.015
        return grasp, grasp and z > LIFT, self.held_up_s >= 0.5

    def privileged(self, data) -> dict:
        p, R = self.obj_pose(data)
        return {"obj_pos": p, "obj_mat": R, "fin_center_z": self.half[2]}

    def metrics(self, data) -> dict:
        return {"height_mm": round(1e3 * float(self.obj_pose(data)[0][2]), 1)}

    def failure_reason(self, data, stages) -> str:
        lost = self.grasp_failure(data, stages, "not_grasped")
        return lost or ("too_low" if not stages[1] else "timeout")


class LiftBlockExpert(Expert):
    def script(self):
        yield from self.grasp_and_lift(lift=0.08)
        yield from self.wait(10)


TOY = TaskSpec(
    name="lift_block",
    instruction="lift the orange block",
    display="Lift Block",
    stage_names=("Grasp", "Lift", "Hold"),
    task=LiftBlock,
    expert=LiftBlockExpert,
    failure_reasons=(
        ("not_grasped", "never held"),
        ("dropped", "lost"),
        ("too_low", "held but below 5 cm"),
    ),
    max_steps=80,
)


def test_a_toy_task_is_collected_and_evaluated_through_the_registry(tmp_path):
    from datamodules.format import LeRobotDataset
    from tau.sim.collect import CollectConfig, collect
    from tau.sim.evaluate import EvalConfig, evaluate, print_table

    with registered(TOY):
        assert "lift_block" in parse_tasks("all") and parse_tasks("lift_block") == ("lift_block",)
        root = collect(CollectConfig(task="lift_block", episodes=1, out=str(tmp_path / "ds"), image_size=16))
        ds = LeRobotDataset(root)
        assert ds.num_episodes == 1 and "lift the orange block" in str(ds.tasks)
        log = json.loads((root / "meta" / "tau_sim.json").read_text())
        assert log["episodes"][0]["task"] == "lift_block" and log["failed_seeds"]["lift_block"] == []
        stage = ds.episode_frames(0, ["stage"])["stage"].astype(int).ravel()  # the toy's stages, latched in order
        assert stage[0] == 0 and stage[-1] == 3 and (np.diff(stage) >= 0).all()

        common = dict(tasks="lift_block", trials=1, workers=0, videos=0, out=str(tmp_path / "eval"))
        expert = evaluate(EvalConfig(policy="expert", **common))
        row = expert["per_task"]["lift_block"]
        assert row["rates"] == [100.0, 100.0, 100.0] and row["display"] == "Lift Block"
        assert expert["trials"][0]["failure"] == "" and expert["trials"][0]["metrics"]["height_mm"] > 1e3 * LIFT
        assert max(expert["trials"][0]["traces"]["height_mm"]["values"]) > 1e3 * LIFT

        # a spawned worker process learns the task from the job (it was registered here, at run time)
        zero = evaluate(EvalConfig(policy="zero", max_steps=3, **{**common, "workers": 1}))
        assert zero["per_task"]["lift_block"]["failures"] == {"not_grasped": 1}
        print_table(expert, zero)
    assert "lift_block" not in task_names()
    with pytest.raises(ValueError, match="unknown task 'lift_block'"):
        get_task("lift_block")


def test_rung_3b_refuses_a_task_without_the_object_state():
    """The toy task names no target frame, so it records no privileged vector: `tau.sim.bc` says so."""
    from tau.sim.bc import BCConfig, collect_privileged

    with registered(TOY), pytest.raises(ValueError, match="lift_block.*object state"):
        collect_privileged(BCConfig(tasks="lift_block", episodes=1, workers=0))


def test_registry_rejects_duplicates_bad_specs_and_unknown_names():
    with pytest.raises(ValueError, match="already registered"):
        register_task(get_task("stamp_press"))
    with pytest.raises(ValueError, match="three names"):
        TaskSpec(name="x", instruction="do x", display="X", stage_names=("a", "b"), task=LiftBlock, expert=Expert)
    with pytest.raises(ValueError, match="include 'nominal'"):
        TaskSpec(
            name="x",
            instruction="do",
            display="X",
            stage_names=("a", "b", "c"),
            task=LiftBlock,
            expert=Expert,
            variants=(),
        )
    with pytest.raises(ValueError, match="did you mean 'usb_insertion'"):
        get_task("usb_insertoin")
    with pytest.raises(ValueError, match="no touch-blind expert"):
        TOY.expert_class(blind=True)
    assert TASK_NAMES == ("plug_insertion", "usb_insertion", "stamp_press", "whiteboard_erasing")


def test_the_env_and_the_data_take_the_instruction_from_the_registry():
    from tau.sim.env import EnvConfig, TacAuraEnv

    for name in TASK_NAMES:
        env = TacAuraEnv(EnvConfig(task=name, cameras=()))
        obs = env.reset(0)
        assert obs["task"] == env.instruction == get_task(name).instruction
        assert env.max_steps == get_task(name).max_steps


def test_each_instruction_is_written_once_in_the_simulator():
    """Only registry.py spells the instructions; every other tau/sim module reads them from it."""
    for name in TASK_NAMES:
        text = get_task(name).instruction
        owners = [p.relative_to(SIM).as_posix() for p in SIM.rglob("*.py") if text in p.read_text()]
        assert owners == ["registry.py"], (text, owners)


def test_the_registry_imports_no_simulator():
    code = "import sys, tau.sim.registry as r; r.get_task('stamp_press'); print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"


def _imports(path: Path, modules: set[str]) -> set[str]:
    """tau.sim modules a file imports anywhere (top level or inside functions); `from tau.sim import
    robot` imports the submodule robot (the package itself is imported first in any case)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("tau.sim"):
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                out.add(sub if sub in modules else node.module)
        elif isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("tau.sim")}
    return out


def test_no_import_loops_between_simulator_modules():
    modules = {}
    for p in SIM.rglob("*.py"):
        rel = p.relative_to(SIM.parent.parent).with_suffix("")
        name = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
        modules[name] = p
    graph = {m: {i for i in _imports(p, set(modules)) if i in modules and i != m} for m, p in modules.items()}

    def cycle_from(start):
        stack, seen = [(start, [start])], set()
        while stack:
            node, path = stack.pop()
            for nxt in graph[node]:
                if nxt == start:
                    return [*path, nxt]
                if nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, [*path, nxt]))
        return None

    loops = [c for m in graph if (c := cycle_from(m))]
    assert not loops, loops


def test_moderate_randomization_halves_the_placement_ranges_and_keeps_the_latents():
    from tau.sim.env import EnvConfig, TacAuraEnv

    wide = TacAuraEnv(EnvConfig(task="stamp_press", cameras=()))
    moderate = TacAuraEnv(EnvConfig(task="stamp_press", cameras=(), randomization="moderate"))
    xy_w, xy_m = [], []
    for seed in range(40):
        wide.reset(seed)
        moderate.reset(seed)
        assert wide.task.latent == moderate.task.latent  # the hidden factors do not depend on it
        xy_w.append(wide.task.obj_pose(wide.data)[0][:2])
        xy_m.append(moderate.task.obj_pose(moderate.data)[0][:2])
    xy_w, xy_m = np.array(xy_w), np.array(xy_m)
    # the tool is placed on x in [0.45, 0.55] (wide); moderate: [0.475, 0.525]
    assert xy_m[:, 0].min() >= 0.475 - 1e-3 and xy_m[:, 0].max() <= 0.525 + 1e-3
    assert xy_w[:, 0].min() < 0.47 and xy_w[:, 0].max() > 0.53
    assert np.ptp(xy_m, axis=0).max() < 0.55 * np.ptp(xy_w, axis=0).max()


def test_wide_randomization_draws_exactly_todays_numbers():
    spec = get_task("stamp_press")
    task = spec.task_class()(spec, randomization="wide")
    a, b = np.random.default_rng(3), np.random.default_rng(3)
    assert [task.place(a, 0.45, 0.55) for _ in range(5)] == [float(b.uniform(0.45, 0.55)) for _ in range(5)]
    with pytest.raises(ValueError, match="randomization='huge'"):
        spec.task_class()(spec, randomization="huge")


def test_bad_env_options_fail_early():
    from tau.sim.env import EnvConfig

    with pytest.raises(ValueError, match="camera_preset='tight'"):
        EnvConfig(camera_preset="tight")
    with pytest.raises(ValueError, match="randomization='huge'"):
        EnvConfig(randomization="huge")
    with pytest.raises(ValueError, match="did you mean 'stamp_press'"):
        EnvConfig(task="stamp_pres")
    assert mujoco.__version__.startswith("4.0")
