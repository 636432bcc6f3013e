"""Evaluation levers and diagnostics: chunk execution (executed length, receding horizon, ACT temporal
ensembling), env options from the training data, camera framing, failure reasons, traces, videos."""

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from tau.sim.evaluate import ChunkExecutor, EvalConfig, env_options, evaluate, provenance
from tau.sim.registry import TASK_NAMES, get_task


def _run(executor: ChunkExecutor, steps: int, chunk_fn) -> tuple[list[int], list[np.ndarray]]:
    """Drive the executor for `steps`; chunk_fn(q) is the chunk a query at step q returns. -> (query steps, actions)."""
    queries, actions = [], []
    for t in range(steps):
        if executor.needs_query(t):
            queries.append(t)
            executor.add(t, chunk_fn(t))
        actions.append(executor.action(t))
    return queries, actions


def _ramp(q: int, H: int = 10) -> np.ndarray:
    """A chunk whose action j, predicted at q, encodes both: value 100 q + j (so we can tell who predicted it)."""
    return np.repeat((100.0 * q + np.arange(H))[:, None], 8, axis=1)


def test_receding_horizon_and_executed_chunk_length():
    q, a = _run(ChunkExecutor(replan_steps=5), 12, _ramp)
    assert q == [0, 5, 10]
    assert [x[0] for x in a] == [0, 1, 2, 3, 4, 500, 501, 502, 503, 504, 1000, 1001]
    q, _ = _run(ChunkExecutor(replan_steps=0), 25, _ramp)  # the whole chunk, then re-plan
    assert q == [0, 10, 20]
    q, _ = _run(ChunkExecutor(replan_steps=0, execute_steps=3), 7, _ramp)
    assert q == [0, 3, 6]
    q, _ = _run(ChunkExecutor(replan_steps=4), 9, lambda t: _ramp(t, H=2))  # a short chunk re-plans early
    assert q == [0, 2, 4, 6, 8]
    with pytest.raises(ValueError, match="replan_steps=6 > execute_steps=4"):
        EvalConfig(policy="zero", replan_steps=6, execute_steps=4)


def test_act_temporal_ensembling_weights_the_oldest_prediction_most():
    m = 0.5  # large, so the weights differ visibly (ACT's default is 0.01)
    q, a = _run(ChunkExecutor(replan_steps=1, execute_steps=3, ensemble="act", coeff=m), 6, _ramp)
    assert q == list(range(6))
    # at t = 4 the queries 2, 3, 4 predict step 4 as 202, 301, 400 (oldest first: weights 1, e^-m, e^-2m)
    w = np.exp(-m * np.arange(3))
    assert a[4][0] == pytest.approx(float(w @ np.array([202.0, 301.0, 400.0]) / w.sum()))
    assert a[0][0] == 0.0  # a single prediction is used as is
    _, a = _run(ChunkExecutor(replan_steps=1, ensemble="act", coeff=0.01), 8, lambda t: np.full((10, 8), 7.0))
    assert all(np.allclose(x, 7.0) for x in a)  # agreeing predictions are returned unchanged
    with pytest.raises(ValueError, match="ensemble='mean'"):
        EvalConfig(policy="zero", ensemble="mean")


def test_env_options_come_from_the_training_data_unless_given(capsys):
    trained = SimpleNamespace(sim_env={"randomization": "moderate", "camera_preset": "close"})
    assert env_options(EvalConfig(policy="expert"), trained) == {"randomization": "moderate", "camera_preset": "close"}
    assert env_options(EvalConfig(policy="expert"), SimpleNamespace()) == {
        "randomization": "wide",
        "camera_preset": "standard",
    }
    given = EvalConfig(policy="expert", camera_preset="standard")
    assert env_options(given, trained)["camera_preset"] == "standard"
    assert "differs from the policy's training data (close)" in capsys.readouterr().out


def test_collection_records_the_env_options(tmp_path):
    from tau.sim.collect import CollectConfig, collect, read_env_record

    root = collect(
        CollectConfig(
            task="stamp_press",
            episodes=1,
            out=str(tmp_path / "ds"),
            image_size=16,
            randomization="moderate",
            camera_preset="close",
        )
    )
    rec = read_env_record(root)
    assert rec["randomization"] == "moderate" and rec["camera_preset"] == "close" and rec["image_size"] == 16
    assert rec["tactile"]["height"] == 24 and rec["cameras"] == ["front", "side", "wrist"]
    log = json.loads((root / "meta" / "tau_sim.json").read_text())
    assert log["config"]["randomization"] == "moderate"


def test_close_framing_shows_the_plug_wider_and_keeps_the_workspace_in_view():
    from tau.sim.env import EnvConfig, TacAuraEnv
    from tau.sim.framing import body_geom_corners, pixel_width, project

    widths = {}
    for preset in ("standard", "close"):
        env = TacAuraEnv(EnvConfig(task="plug_insertion", image_size=64, cameras=(), camera_preset=preset))
        w = []
        for seed in (100_000, 100_001, 100_002):
            env.reset(seed)
            w.append(pixel_width(env, "front", env.task.obj_id))
            for cam in ("front", "side"):
                pts = np.concatenate(
                    [body_geom_corners(env.model, env.data, env.task.obj_id), env.task.hole_frame(env.data)[0][None]]
                )
                px = project(env.model, env.data, cam, pts, 64)
                assert np.isfinite(px).all() and px.min() > 0 and px.max() < 64, (preset, cam, seed)
        widths[preset] = np.mean(w)
        env.close()
    assert widths["standard"] > 1.5  # the plug is visible at all at 64 px
    assert widths["close"] > 1.25 * widths["standard"], widths


def test_projection_matches_the_rendered_image():
    """A red marker's projected pixel is where the renderer draws it."""
    from tau.sim.env import EnvConfig, TacAuraEnv
    from tau.sim.framing import project

    env = TacAuraEnv(EnvConfig(task="plug_insertion", image_size=64, cameras=()))
    env.reset(0)
    seg_px = []
    r = env.renderer
    r.enable_segmentation_rendering()
    r.update_scene(env.data, camera="front")
    seg = r.render()[..., 0]
    r.disable_segmentation_rendering()
    tip = env.model.geom("peg_tip").id
    rows, cols = np.nonzero(seg == tip)
    seg_px = np.array([cols.mean() + 0.5, rows.mean() + 0.5])
    centre = env.data.geom_xpos[tip][None]
    assert np.abs(project(env.model, env.data, "front", centre, 64)[0] - seg_px).max() < 1.5


@pytest.mark.parametrize("task", TASK_NAMES)
def test_a_policy_that_holds_still_fails_for_the_first_stages_reason(task):
    res = evaluate(EvalConfig(policy="zero", tasks=task, trials=1, workers=0, videos=0, max_steps=3, out="unused"))
    first = {"plug_insertion": "not_grasped", "usb_insertion": "not_grasped"}.get(task, "not_picked")
    assert res["trials"][0]["failure"] == first and res["per_task"][task]["failures"] == {first: 1}
    assert set(get_task(task).failures) >= {first, "timeout", "dropped"}
    if first == "not_grasped":  # the plug never entered the hole: no depth (not the table's height)
        assert res["trials"][0]["metrics"]["max_depth_mm"] is None
        assert res["per_task"][task]["metrics_mean"]["max_depth_mm"] is None


def test_replay_through_chunks_and_the_stamp_force_trace(tmp_path):
    common = dict(tasks="stamp_press", trials=1, workers=0, videos=0, out=str(tmp_path))
    res = evaluate(EvalConfig(policy="replay", horizon=10, replan_steps=10, **common))
    trial = res["trials"][0]
    assert trial["success"] and trial["failure"] == ""
    force = trial["traces"]["force_n"]
    assert force["hz"] == 40 and len(force["values"]) == 4 * trial["steps"]  # every tactile frame
    assert trial["metrics"]["peak_force_n"] == pytest.approx(max(force["values"]), abs=0.01)
    assert 10.0 <= trial["metrics"]["peak_force_n"] <= 45.0
    ens = evaluate(EvalConfig(policy="replay", replan_steps=1, ensemble="act", **common))
    assert ens["trials"][0]["success"]  # agreeing predictions: the ensemble executes the recording
    prov = res["provenance"]
    assert len(prov["git_commit"].split("-")[0]) == 40 and prov["wall_s"] > 0 and prov["machine"]["cpu_count"] >= 1


def test_wiping_coverage_over_time(tmp_path):
    res = evaluate(
        EvalConfig(policy="expert", tasks="whiteboard_erasing", trials=1, workers=0, videos=0, out=str(tmp_path))
    )
    trial = res["trials"][0]
    cov = trial["traces"]["coverage"]["values"]
    assert trial["success"] and np.all(np.diff(cov) >= 0) and cov[0] == 0.0
    assert cov[-1] == pytest.approx(trial["metrics"]["coverage"], abs=1e-3) and cov[-1] >= 0.95


def test_touch_blind_stamp_presses_at_a_fixed_depth_and_misses_a_low_paper():
    """Without force feedback the stamp is pressed 6 mm below the mean paper height, whatever the
    paper's real height: on a low paper it never touches (no_contact), where the full expert stamps."""
    from tau.sim.env import EnvConfig, TacAuraEnv
    from tau.sim.evaluate import trial_record
    from tau.sim.experts import ExpertConfig
    from tau.sim.experts_contact import BLIND_PRESS_DEPTH
    from tau.sim.registry import make_expert

    env = TacAuraEnv(EnvConfig(task="stamp_press", cameras=()))
    seed = next(s for s in range(100) if env.reset(s) and env.task.latent["surface_height_mm"] < 10.0)
    outcome = {}
    for blind in (False, True):
        env.reset(seed)
        ex = make_expert(env, ExpertConfig(noise=False), seed, blind=blind)
        pressed, steps = [], 0
        while steps < env.max_steps:
            _, info = env.step(ex.act())
            steps += 1
            if getattr(ex, "depth", None) is not None and ex.near_contact:
                pressed.append(ex.depth)
            if info["success"] or ex.done:
                break
        outcome[blind] = trial_record(env, info, steps, traces=False)
        if blind:
            assert min(pressed) == pytest.approx(-BLIND_PRESS_DEPTH)
    assert outcome[False]["success"]
    assert outcome[True]["stages"] == [True, False, False] and outcome[True]["failure"] == "no_contact"


def test_slip_blind_insertion_keeps_the_pre_slip_in_hand_pose():
    from tau.sim.env import EnvConfig, TacAuraEnv
    from tau.sim.evaluate import trial_record
    from tau.sim.experts import ExpertConfig
    from tau.sim.registry import make_expert

    env = TacAuraEnv(EnvConfig(task="plug_insertion", cameras=()))
    seed = next(s for s in range(100) if env.reset(s) and abs(env.task.latent["slip_angle_deg"]) > 8.5)
    env.reset(seed)
    ex = make_expert(env, ExpertConfig(noise=False), seed, blind=True)
    errors, steps = [], 0  # believed vs true object position, before and after the slip
    while steps < env.max_steps:
        _, info = env.step(ex.act())
        steps += 1
        if ex.in_hand is not None:
            errors.append(
                (env.task.latent["applied"], np.linalg.norm(ex.priv()["obj_pos"] - env.privileged()["obj_pos"]))
            )
        if info["success"] or ex.done:
            break
    before = [e for applied, e in errors if not applied]
    after = [e for applied, e in errors if applied]
    assert before and max(before) < 1e-3  # up to the slip it knows where the plug is (within the grasp's sag)
    slip_m = 0.06 * math.sin(math.radians(8.5))  # the tip is ~6 cm below the pads
    assert after and np.median(after) > 0.5 * slip_m
    rec = trial_record(env, info, steps, traces=False)
    assert not rec["success"] and rec["failure"] in ("misaligned", "jammed")


def test_video_frames_show_both_tactile_maps_and_the_stages():
    from tau.sim.video import STAGE_BAR_PX, colour_wheel, heat, mosaic, tactile_panel

    zero = {p: np.zeros((3, 24, 32), np.float32) for p in ("left", "right")}
    assert tactile_panel(zero, 64).max() == 0  # no contact: black
    pressed = {p: v.copy() for p, v in zero.items()}
    pressed["left"][0, 8:16, 10:20] = 300.0
    panel = tactile_panel(pressed, 64)
    assert panel[:24, :32].max() == 255 and panel[24:].max() == 0  # the left pad's normal map, top left
    assert np.all(np.diff(heat(np.linspace(0, 300, 5), 300.0).sum(-1)) > 0)  # brighter with pressure
    dirs = [colour_wheel(np.array([[c]]), np.array([[s]]), 1.0)[0, 0] for c, s in ((1, 0), (0, 1), (-1, 0), (0, -1))]
    assert len({tuple(np.round(d, 2)) for d in dirs}) == 4 and all(np.isclose(np.max(d), 1.0) for d in dirs)
    obs = {"images": {c: np.zeros((64, 64, 3), np.uint8) for c in ("front", "side", "wrist")}, "tactile": pressed}
    frame = mosaic(obs, (True, False, False))
    assert frame.shape == (64 + STAGE_BAR_PX, 4 * 64, 3)
    bar = frame[64 + 1 :]
    assert bar[:, 10, 1].max() == 200 and bar[:, 100, 1].max() == 90  # stage 1 lit, stage 2 not


def test_results_carry_the_command_and_the_machine(tmp_path):
    prov = provenance("python eval.py policy=zero", 1.25)
    assert prov["command"] == "python eval.py policy=zero" and prov["wall_s"] == 1.2
    assert set(prov["machine"]) == {"platform", "cpu", "cpu_count"}


def test_ladder_table_from_hand_made_results(tmp_path):
    from tau.sim.ladder import RUNGS, rung_args, table

    def result(name, rates, failures):
        per_task = {
            "stamp_press": {
                "display": "Stamp Press",
                "stage_names": ["Pick", "Contact", "Stamp"],
                "rates": rates,
                "n": 20,
                "failures": failures,
            }
        }
        prov = {"command": f"python eval.py policy={name}", "git_commit": "abc", "wall_s": 12.5}
        return {"name": name, "per_task": per_task, "avg": rates[2], "provenance": prov}

    for name, rates, fails in (
        ("expert_blind", [100.0, 75.0, 35.0], {"no_contact": 5, "too_light": 8}),
        ("expert", [100.0, 100.0, 100.0], {}),
    ):
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps(result(name, rates, fails)))
    (tmp_path / "bc_dart").mkdir()  # rung 3b: its wall time is collection + training + evaluation
    (tmp_path / "bc_dart" / "results.json").write_text(
        json.dumps({**result("bc_dart", [100.0, 100.0, 90.0], {"dropped": 2}), "bc": {"wall_s": 600.0}})
    )
    md = table(tmp_path)
    lines = md.splitlines()
    assert lines[2].startswith("| expert | 20 / 20 / 20 of 20 | 100.0 | 12.5")  # rung order, not file order
    assert lines[3].startswith("| expert_blind | 20 / 15 / 7 of 20 | 35.0")
    assert lines[4].startswith("| bc_dart | 20 / 20 / 18 of 20 | 90.0 | 600.0")
    assert "| expert_blind | no_contact 5, too_light 8 |" in md
    assert (tmp_path / "ladder.csv").read_text().splitlines()[0].startswith("rung,Stamp Press,avg,wall_s,command")
    assert rung_args("replay_k5", "R")[:3] == ["policy=replay", "horizon=10", "replan_steps=5"]
    assert "expert_blind" in RUNGS
    with pytest.raises(ValueError, match="unknown rung"):
        rung_args("expert_deaf", "R")


def test_codec_roundtrip_is_for_checkpoints_and_passes_each_frame_through_the_codec(monkeypatch):
    import tau.sim.evaluate as ev
    from datamodules import video

    with pytest.raises(ValueError, match="codec_roundtrip"):
        ev.EvalConfig(policy="expert", codec_roundtrip=True)
    seen = []
    monkeypatch.setattr(video, "codec_roundtrip", lambda frame: seen.append(frame) or frame + 1)
    policy = ev._CkptPolicy.__new__(ev._CkptPolicy)  # only the frame path, no checkpoint
    frame = np.zeros((4, 4, 3), np.uint8)
    policy.codec_roundtrip = False
    assert policy._frame(frame) is frame and not seen
    policy.codec_roundtrip = True
    assert policy._frame(frame).max() == 1 and len(seen) == 1


def test_ladder_table_orders_the_numbers_in_row_names_by_value():
    from tau.sim.ladder import _natural

    names = ["bc_dart_err10mm", "bc_dart_err2.5mm", "bc_dart_err0mm", "head_r10", "head_r1_ns0", "head_r5"]
    assert sorted(names, key=_natural) == [
        "bc_dart_err0mm",
        "bc_dart_err2.5mm",
        "bc_dart_err10mm",
        "head_r1_ns0",
        "head_r5",
        "head_r10",
    ]
