# The embedded default: TacAura-Sim, the four tasks collected by the scripted experts in MuJoCo, made
# on first use and cached (re-collected when its parameters or the simulator's SIM_VERSION change).
# `data.root=DIR` collects into DIR only if DIR is empty, missing or a set the simulator made there;
# anything else is refused (never deleted). Every field: datamodules.datamodule.TacAuraDataConfig.
_target_: datamodules.TacAuraDataModule
_convert_: all
root: ${paths.cache_dir}/sim-v1
generator:
  _target_: tau.sim.collect.ensure_dataset
  _partial_: true
  tasks: all
  episodes_per_task: 10
  seed: 0
  image_size: ${backbone.image_size}
  # DART execution noise (rad; 0 = off): tau.sim.experts.ExpertConfig.dart_std, README "Recovery data"
  dart_std: 0.0
cameras: [front, side, wrist]
target_cameras: ${tau_view_cameras:${ssl.view}}
image_size: ${backbone.image_size}
tactile_size: ${backbone.image_size}
action_horizon: ${backbone.action_horizon}
future_offsets: ${ssl.offsets}
batch_size: 8
num_workers: 0
val_fraction: 0.1
split_seed: 0
augment: false
seed: ${seed}
pin_memory: false
cache_mb: 512.0         # per-worker budget of decoded episodes
action_mode: absolute   # absolute | delta (7 joints relative to the state at t; gripper absolute)
delta_joints: 7         # with action_mode=delta: the first 7 action dims (joints) relative to the state
state_noise_std: 0.0    # training-only Gaussian noise on the state the policy reads (raw units, rad); 0 = off
state_noise_dims: 7     # the first 7 state dims (the joints) get it, not the gripper
shear_norm: shared      # shared (one scale for the 2-channel shear map) | per_channel
tasks: null             # null = every task (one multi-task policy) | [task text, ...] (e.g. one policy per task)
stats_dir: ${paths.output_dir}  # statistics the run computes go here, never into the data set
