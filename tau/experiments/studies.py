"""The studies of the τ paper as data: rows -> overrides, the variants and tasks they are evaluated on, and scales.

A study is a table of rows; each row is a list of `train.py` overrides (one line each), trained with
`seeds` seeds and evaluated closed loop on the study's variants. A scale is the set of overrides
every train and eval job of a study gets: `cpu` is this repository's CPU-scale recipe
(conf/experiment/sim_recipe.yaml), `gpu` the paper's scale (conf/experiment/sim_gpu.yaml), `toy` a
few steps for the tests (conf/experiment/sim_toy.yaml).

Paper numbers (final-stage success %, plug / USB / stamp / eraser) are the τ paper's Tables 1-2 and
its generalization figure's text (Sec. 4.4), kept here to print beside the measured ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field

TASKS = ("plug_insertion", "usb_insertion", "stamp_press", "whiteboard_erasing")


@dataclass(frozen=True)
class Row:
    """One configuration of a study: a name (directory), the paper's label, its train.py overrides.

    requires: a model `_target_` that must be importable for the row to run (rows of models not in
    this checkout are reported as not run, with the reason).
    base: the row of `BASE` it is fine-tuned from when its study `uses_base`: a base of its own
        backbone architecture (a π0 model cannot start from π0.5 weights, nor the reverse)."""

    name: str
    label: str
    overrides: tuple[str, ...]
    requires: str | None = None
    eval_steps: tuple[int, ...] = ()  # earlier checkpoints (step_XXXXXX) also evaluated (nominal): success vs step
    base: str = "pi05_base"
    eval_overrides: tuple[str, ...] = ()  # eval.py overrides of every evaluation (e.g. the env it is scored in)


@dataclass(frozen=True)
class Study:
    name: str
    title: str
    rows: tuple[Row, ...]
    variants: tuple[str, ...] = ("nominal",)
    tasks: tuple[str, ...] = TASKS
    # final-stage success % per row name and task (and per variant for the generalization study)
    paper: dict = field(default_factory=dict)
    # eval trials per (task, variant) relative to the scale's: 2 = both object / distractor sets get a full set
    trials_factor: int = 1
    uses_base: bool = True  # fine-tuned from the pretrained base (backbone.init), as the paper starts from π0.5


@dataclass(frozen=True)
class Scale:
    """Overrides of every job of a study at one scale, and the commands' defaults."""

    name: str
    train: tuple[str, ...]
    eval: tuple[str, ...]
    trials: int
    seeds: int
    base: tuple[str, ...] = ()  # the base's train overrides (its own data set and length)
    env: dict = field(default_factory=dict)


# π0 at a scale's size: the scale picks a π0.5-architecture size (tiny, small), π0 needs its backbone's
# architecture (the state as a suffix token; tau.backbone.config.Pi05Config.arch) at that size.
PI0_BACKBONE = ("backbone.arch=pi0", "backbone.state_encoding=suffix")

TAU_WRIST = Row("tau_wrist", "τ-Wrist^Sup.", ("model=tau", "ablation=full", "ssl.view=wrist"))
PI05 = Row("pi05", "π0.5", ("ablation=no_tactile",))

TABLE2 = Study(
    name="table2",
    title="Ablation on τ-Wrist (paper Table 2, incremental removal)",
    rows=(
        Row("tau_wrist", "τ (Ours)", ("model=tau", "ablation=full", "ssl.view=wrist")),
        Row("no_action_seq", "w/o Action Seq.", ("model=tau", "ablation=no_action_seq", "ssl.view=wrist")),
        Row("no_ssl", "w/o SSL", ("model=tau", "ablation=no_ssl", "ssl.view=wrist")),
        Row("no_tactile", "w/o Tactile Module (= π0.5)", ("ablation=no_tactile",)),
    ),
    paper={
        "tau_wrist": (60, 40, 90, 95),
        "no_action_seq": (55, 30, 75, 75),
        "no_ssl": (50, 25, 70, 60),
        "no_tactile": (20, 20, 35, 40),
    },
)


def _table1_paper() -> dict:
    """Final-stage rates of paper Table 1, from its one source in this repository (tau/models/table1.py)."""
    from tau.models.table1 import TABLE1 as ROWS
    from tau.models.table1 import TASKS as T1_TASKS

    return {name: tuple(row.paper[t][2] for t in T1_TASKS) for name, row in ROWS.items()}


TABLE1 = Study(
    name="table1",
    title="Models and supervision views (paper Table 1)",
    rows=(
        Row("pi0", "π0", ("model=pi0", *PI0_BACKBONE), requires="tau.models.pi0.Pi0", base="pi0_base"),
        PI05,
        Row("forcevla", "ForceVLA†", ("model=forcevla",), requires="tau.models.forcevla.ForceVLAModel"),
        Row("forceflow", "ForceFlow†", ("model=forceflow",), requires="tau.models.forceflow.ForceFlowModel"),
        Row("trex", "T-Rex†", ("model=trex",), requires="tau.models.trex.TRexModel"),
        TAU_WRIST,
        Row("tau_front", "τ-Front^Sup.", ("model=tau", "ablation=full", "ssl.view=front")),
        Row("tau_dual", "τ-DualView^Sup.", ("model=tau", "ablation=full", "ssl.view=dual")),
    ),
    paper=_table1_paper(),
)

GENERALIZATION = Study(
    name="generalization",
    title="Zero-shot generalization: unseen objects and distractor sets (paper Sec. 4.4)",
    rows=(TAU_WRIST, PI05),
    variants=("nominal", "unseen_objects", "distractors"),
    tasks=("usb_insertion", "whiteboard_erasing"),
    trials_factor=2,  # each of the two object / distractor sets gets the scale's full trial count
    # τ-Wrist's final-stage success (%): in-distribution, set 1, set 2 (paper Sec. 4.4 text)
    paper={
        "tau_wrist": {
            "usb_insertion": {"nominal": (40,), "unseen_objects": (25, 35), "distractors": (20, 25)},
            "whiteboard_erasing": {"nominal": (95,), "unseen_objects": (90, 90), "distractors": (95, 95)},
        }
    },
)

# DART execution noise of the ladder's recovery-data rows (rad; ours: rung 3b, `python -m tau.sim.bc`, measured
# it, results/sim/ladder/notes.md)
DART = "data.generator.dart_std=0.01"
# the perception bottleneck (object_aux λ = 10, 4 object tokens) at batch 32 and peak lr 3e-3, DART demonstrations
BOTTLENECK_B32 = ("model.object_aux=10.0", "model.object_tokens=4", "data.batch_size=32", "optim.lr=3e-3", DART)

# The learnability ladder's trained rungs (issue 14; rungs 1-2, the experts and the replay, are
# `python -m tau.sim.ladder`): each row changes one lever of the recipe, trained from scratch, one seed.
LADDER = Study(
    name="ladder",
    title="Learnability ladder, rungs 3-7 (trained policies; rungs 1-2 are the simulator's)",
    rows=(
        Row("privileged", "3: π0.5 head on privileged object state, no image", ("model=privileged",)),
        Row(
            "privileged_delta",
            "3: the same, delta joint actions",
            ("model=privileged", "data.action_mode=delta"),
        ),
        Row(
            "privileged_9k",
            "3/6: the privileged head, 9,000 steps",
            ("model=privileged", "trainer.max_steps=9000"),
            eval_steps=(6000,),
        ),
        Row("pi05_64px", "4: π0.5 (vision), 64 px", ("ablation=no_tactile", "backbone.image_size=64")),
        Row("pi05_96px", "4: π0.5 (vision), 96 px (the recipe)", ("ablation=no_tactile",), eval_steps=(1000, 2000)),
        Row("pi05_128px", "4: π0.5 (vision), 128 px", ("ablation=no_tactile", "backbone.image_size=128")),
        Row("pi05_10demos", "5: π0.5, 10 demos/task", ("ablation=no_tactile", "data.generator.episodes_per_task=10")),
        Row("pi05_50demos", "5: π0.5, 50 demos/task", ("ablation=no_tactile", "data.generator.episodes_per_task=50")),
        Row("pi05_cpu_size", "7: π0.5, the cpu size (~5M)", ("ablation=no_tactile", "backbone=cpu")),
        Row("tau_96px", "τ-Wrist at the recipe, from scratch", ("model=tau", "ablation=full", "ssl.view=wrist")),
        # recovery data: the demonstrations collected with DART execution noise (tau.sim.experts.ExpertConfig)
        Row("pi05_dart", "4: π0.5 (vision), DART demonstrations (0.01 rad)", ("ablation=no_tactile", DART)),
        Row(
            "tau_dart",
            "τ-Wrist, DART demonstrations (0.01 rad)",
            ("model=tau", "ablation=full", "ssl.view=wrist", DART),
        ),
        Row("privileged_dart", "3: the privileged head, DART demonstrations (0.01 rad)", ("model=privileged", DART)),
        # where the head loses against rung 3b's MLP at the same inputs, data and budget: its width, or the
        # variance of the flow-matching gradient at batch 8 (4x the samples per step, same step count)
        Row(
            "privileged_dart_cpu",
            "3/7: the privileged head at the cpu size (expert width 128), DART demonstrations",
            ("model=privileged", "backbone=cpu", DART),
        ),
        Row(
            "privileged_dart_b32",
            "3/6: the privileged head at batch 32, DART demonstrations",
            ("model=privileged", "data.batch_size=32", DART),
        ),
        Row(
            "privileged_dart_zscore",
            "3: the privileged head, object state standardized with the data statistics, DART demonstrations",
            ("model=privileged", "model.input_norm=zscore", DART),
        ),
        Row(
            "privileged_dart_ema",
            "3: the privileged head with EMA weights (decay 0.999), DART demonstrations",
            ("model=privileged", "callbacks=ema", DART),
        ),
        Row(
            "privileged_dart_lr3e-4",
            "3: the privileged head at peak lr 3e-4 (the recipe's 1e-3), DART demonstrations",
            ("model=privileged", "optim.lr=3e-4", DART),
        ),
        Row(
            "privileged_dart_lr3e-3",
            "3: the privileged head at peak lr 3e-3, DART demonstrations",
            ("model=privileged", "optim.lr=3e-3", DART),
        ),
        # the two levers that raised the head's first stages most, together (4x the samples per step, 3x the lr)
        Row(
            "privileged_dart_b32_lr3e-3",
            "3/6: the privileged head at batch 32 and peak lr 3e-3, DART demonstrations",
            ("model=privileged", "data.batch_size=32", "optim.lr=3e-3", DART),
        ),
        # copying the joint state (tau.sim.probe: this head's feedback gain on q is ~0.5, the MLP's ~0.2):
        # training-only noise on the state it reads (0.05 rad on the joints)
        Row(
            "privileged_dart_lr3e-3_state_noise",
            "3: the privileged head at peak lr 3e-3, state noise 0.05 rad in training, DART demonstrations",
            ("model=privileged", "optim.lr=3e-3", "data.state_noise_std=0.05", DART),
        ),
        # the same network without the flow objective (model.action_head=regression: the chunk's MSE, one pass)
        Row(
            "privileged_dart_regression",
            "3: the privileged network trained as a regressor, DART demonstrations",
            ("model=privileged", "model.action_head=regression", DART),
        ),
        Row(
            "pi05_dart_regression",
            "4: π0.5 (vision) trained as a regressor, DART demonstrations",
            ("ablation=no_tactile", "model.action_head=regression", DART),
        ),
        Row(
            "pi05_dart_lr3e-3",
            "4: π0.5 (vision) at peak lr 3e-3, DART demonstrations",
            ("ablation=no_tactile", "optim.lr=3e-3", DART),
        ),
        # the levers that raised the first stages, together: no state to copy (delta) and the higher peak lr
        Row(
            "privileged_dart_delta_lr3e-3",
            "3: the privileged head, delta joint actions at peak lr 3e-3, DART demonstrations",
            ("model=privileged", "data.action_mode=delta", "optim.lr=3e-3", DART),
        ),
        Row(
            "pi05_dart_delta_lr3e-3",
            "4: π0.5 (vision), delta joint actions at peak lr 3e-3, DART demonstrations",
            ("ablation=no_tactile", "data.action_mode=delta", "optim.lr=3e-3", DART),
        ),
        # the head's best lever (4x the samples per step at the 3x peak lr) carried to vision
        Row(
            "pi05_dart_b32_lr3e-3",
            "4/6: π0.5 (vision) at batch 32 and peak lr 3e-3, DART demonstrations",
            ("ablation=no_tactile", "data.batch_size=32", "optim.lr=3e-3", DART),
        ),
        # the patch-size lever: 8 px patches (12 x 12 tokens per camera at 96 px) against the tiny size's 16 (6 x 6)
        Row(
            "pi05_dart_lr3e-3_patch8",
            "4: π0.5 (vision), 8 px patches at peak lr 3e-3, DART demonstrations",
            ("ablation=no_tactile", "backbone.vision.patch_size=8", "optim.lr=3e-3", DART),
        ),
        # a convolutional tower (ours, Pi05Config.vision_tower=cnn: stride-2 convs and residual blocks with the
        # ViT's token grid), the standard from-scratch encoder of visuomotor policies: does locality let it see?
        Row(
            "pi05_dart_lr3e-3_cnn",
            "4: π0.5 (vision) with a convolutional vision tower, peak lr 3e-3, DART demonstrations",
            ("ablation=no_tactile", "backbone.vision_tower=cnn", "optim.lr=3e-3", DART),
        ),
        # the conv tower grasps no more than the ViT: does the policy read its joint state instead of the images
        # (the joint state alone locates the object to 20-25 mm, the vision rows' level)? Training-only state noise
        Row(
            "pi05_dart_lr3e-3_state_noise",
            "4: π0.5 (vision) at peak lr 3e-3, state noise 0.05 rad in training, DART demonstrations",
            ("ablation=no_tactile", "optim.lr=3e-3", "data.state_noise_std=0.05", DART),
        ),
        Row(
            "pi05_dart_lr3e-3_state_noise0.2",
            "4: π0.5 (vision) at peak lr 3e-3, state noise 0.2 rad in training, DART demonstrations",
            ("ablation=no_tactile", "optim.lr=3e-3", "data.state_noise_std=0.2", DART),
        ),
        # tau.sim.probe: the vision rows' reach hardly follows the object (object gain 0.3-19 % of the MLP's).
        # Two levers that make the object's position matter to the loss: no joint state to read the approach
        # from (Pi05Config.state_encoding=none), and demonstrations under the wider placement (evaluated under
        # the paper's moderate randomization, as every row)
        Row(
            "pi05_dart_lr3e-3_no_state",
            "4: π0.5 (vision) without the joint state, peak lr 3e-3, DART demonstrations",
            ("ablation=no_tactile", "backbone.state_encoding=none", "optim.lr=3e-3", DART),
        ),
        # without the state, an absolute joint target must be read from the images to a few hundredths of a rad;
        # a delta target only says where to move (the processor adds the measured state back at inference)
        Row(
            "pi05_dart_lr3e-3_no_state_delta",
            "4: π0.5 (vision) without the joint state, delta joint actions, peak lr 3e-3, DART demonstrations",
            ("ablation=no_tactile", "backbone.state_encoding=none", "data.action_mode=delta", "optim.lr=3e-3", DART),
        ),
        Row(
            "pi05_dart_lr3e-3_wide",
            "4: π0.5 (vision) on demonstrations under wide placement, peak lr 3e-3, DART demonstrations",
            ("ablation=no_tactile", "data.generator.randomization=wide", "optim.lr=3e-3", DART),
            eval_overrides=("randomization=moderate",),
        ),
        Row(
            "pi05_cnn",
            "4: π0.5 (vision) with a convolutional vision tower, the recipe",
            ("ablation=no_tactile", "backbone.vision_tower=cnn"),
        ),
        # tau.sim.perception: the untrained tower's tokens locate the object better than the trained ones'
        # (linear read-out on held-out seeds); the same row with the tower kept at its initialization
        Row(
            "pi05_dart_lr3e-3_frozen_vision",
            "4: π0.5 (vision), the vision tower frozen at its initialization, peak lr 3e-3, DART demonstrations",
            ("ablation=no_tactile", "backbone.finetune.freeze_vision=true", "optim.lr=3e-3", DART),
        ),
        # the tower overfits (tau.sim.perception: trained tokens locate the object worse than at initialization);
        # π0.5's image augmentation (data.augment: 95 % crop and ±5° on the fixed cameras, colour jitter on all)
        Row(
            "pi05_dart_lr3e-3_augment",
            "4: π0.5 (vision) with π0.5's image augmentation, peak lr 3e-3, DART demonstrations",
            ("ablation=no_tactile", "data.augment=true", "optim.lr=3e-3", DART),
        ),
        Row(
            "pi05_dart_b32_lr3e-3_augment",
            "4/6: π0.5 (vision) with π0.5's image augmentation, batch 32 and peak lr 3e-3, DART demonstrations",
            ("ablation=no_tactile", "data.augment=true", "data.batch_size=32", "optim.lr=3e-3", DART),
        ),
        Row(
            "tau_dart_regression",
            "τ-Wrist trained as a regressor, DART demonstrations",
            ("model=tau", "ablation=full", "ssl.view=wrist", "model.action_head=regression", DART),
        ),
        # perception supplied: the tower taught where the object is by a training-only target (ours,
        # Pi05ModelConfig.object_aux: its image tokens regress the recorded object state; the policy never reads
        # it). The vision rows lose at perception (tau.sim.perception); does vision grasp once the tower sees?
        Row(
            "pi05_dart_object_aux",
            "4: π0.5 (vision) with the object-state auxiliary loss (λ = 1), DART demonstrations",
            ("ablation=no_tactile", "model.object_aux=1.0", DART),
        ),
        Row(
            "pi05_dart_lr3e-3_object_aux",
            "4: π0.5 (vision) with the object-state auxiliary loss (λ = 1), peak lr 3e-3, DART demonstrations",
            ("ablation=no_tactile", "model.object_aux=1.0", "optim.lr=3e-3", DART),
        ),
        Row(
            "pi05_dart_b32_lr3e-3_object_aux",
            "4/6: π0.5 (vision) with the object-state auxiliary loss (λ = 1), batch 32, peak lr 3e-3, DART demonstrations",
            ("ablation=no_tactile", "model.object_aux=1.0", "data.batch_size=32", "optim.lr=3e-3", DART),
        ),
        # a perception bottleneck (ours, Pi05ModelConfig.object_tokens): the head's prediction of the object state
        # from the images also enters the prefix as 4 tokens, as the privileged head reads the true state
        Row(
            "pi05_dart_lr3e-3_object_tokens",
            "4: π0.5 (vision) reading its predicted object state as 4 prefix tokens (object_aux λ = 1), peak lr 3e-3, "
            "DART demonstrations",
            ("ablation=no_tactile", "model.object_aux=1.0", "model.object_tokens=4", "optim.lr=3e-3", DART),
        ),
        Row(
            "pi05_dart_lr3e-3_object_tokens_aux10",
            "4: π0.5 (vision) reading its predicted object state as 4 prefix tokens (object_aux λ = 10), peak lr "
            "3e-3, DART demonstrations",
            ("ablation=no_tactile", "model.object_aux=10.0", "model.object_tokens=4", "optim.lr=3e-3", DART),
        ),
        # the bottleneck with the orientations the privileged head also reads (the objects' yaw varies by ±15°)
        Row(
            "pi05_dart_lr3e-3_object_tokens_rot",
            "4: π0.5 (vision) reading its predicted object state and orientations as 4 prefix tokens (object_aux "
            "λ = 10), peak lr 3e-3, DART demonstrations",
            (
                "ablation=no_tactile",
                "model.object_aux=10.0",
                "model.object_aux_targets=[obj_pos_dm,target_pos_dm,obj_minus_tcp_cm,obj_rot6,target_rot6]",
                "model.object_tokens=4",
                "optim.lr=3e-3",
                DART,
            ),
        ),
        # the bottleneck at the batch that lifted the privileged head's first stages to 85-100 % (batch 32)
        Row(
            "pi05_dart_b32_lr3e-3_object_tokens_aux10",
            "4/6: π0.5 (vision) reading its predicted object state as 4 prefix tokens (object_aux λ = 10), batch 32, "
            "peak lr 3e-3, DART demonstrations",
            ("ablation=no_tactile", *BOTTLENECK_B32),
        ),
        # the same with the convolutional tower, whose tokens at initialization locate the object best (13 mm)
        Row(
            "pi05_dart_b32_lr3e-3_cnn_object_tokens_aux10",
            "4/6: π0.5 (vision), a convolutional tower reading its predicted object state as 4 prefix tokens "
            "(object_aux λ = 10), batch 32, peak lr 3e-3, DART demonstrations",
            ("ablation=no_tactile", "backbone.vision_tower=cnn", *BOTTLENECK_B32),
        ),
        # rung 6 for vision: 5x the recipe's steps (~3 passes over the DART set against 0.6); the paper trains
        # 30,000 steps, beyond a 2-core session (τ-Wrist trains at half π0.5's step rate here)
        Row(
            "pi05_dart_15k",
            "4/6: π0.5 (vision), 15,000 steps, DART demonstrations",
            ("ablation=no_tactile", "trainer.max_steps=15000", DART),
            eval_steps=(5000, 10000),
        ),
        Row(
            "pi05_dart_lr3e-3_15k",
            "4/6: π0.5 (vision) at peak lr 3e-3, 15,000 steps, DART demonstrations",
            ("ablation=no_tactile", "optim.lr=3e-3", "trainer.max_steps=15000", DART),
            eval_steps=(5000, 10000),
        ),
    ),
    uses_base=False,
)

STUDIES: dict[str, Study] = {s.name: s for s in (TABLE2, TABLE1, GENERALIZATION, LADDER)}

SCALES: dict[str, Scale] = {
    "cpu": Scale(
        "cpu",
        train=("experiment=sim_recipe",),
        eval=("workers=2", "videos=1"),
        trials=20,
        seeds=3,
        base=("experiment=sim_base",),
        # a shared 2-core machine: one torch thread per process (two threads measured ~10x slower under load)
        env={"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
    ),
    "gpu": Scale(
        "gpu",
        train=("experiment=sim_gpu",),
        eval=("workers=4", "videos=2", "device=cuda"),
        trials=20,
        seeds=3,
        base=("experiment=sim_gpu_base",),
    ),
    "toy": Scale(
        "toy",
        train=("experiment=sim_toy",),
        eval=("workers=0", "videos=0", "traces=false", "max_steps=12"),
        trials=1,
        seeds=2,
        base=("experiment=sim_toy", "data.generator.variant='nominal,distractors'"),
        env={"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"},
    ),
}

# The multi-task bases (no touch): all four tasks and their variants, trained once per scale, one per backbone
# architecture: π0.5's for every row but π0, π0's for the π0 row (the paper fine-tunes π0 from π0's weights).
# A base is trained when a row that needs it runs first (`python -m tau.experiments base` trains pi05_base;
# `... base rows=pi0_base` the π0 one).
BASE = Study(
    name="base",
    title="Pretrained multi-task bases (no touch): four tasks, nominal + unseen objects + distractors",
    rows=(
        Row("pi05_base", "π0.5 base", ("ablation=no_tactile",)),
        Row("pi0_base", "π0 base", ("model=pi0", *PI0_BACKBONE), requires="tau.models.pi0.Pi0"),
    ),
    uses_base=False,
)
