# A converted TacAura (or any τ-format LeRobot v3) data set: python train.py data=tacaura data.root=DIR
# data.root is required (no default, no generator): without it the run stops naming data.root.
# Every field: datamodules.datamodule.TacAuraDataConfig.
_target_: datamodules.TacAuraDataModule
_convert_: all
root: ???
generator: null
cameras: [front, side, wrist]
target_cameras: ${tau_view_cameras:${ssl.view}}
image_size: ${backbone.image_size}
tactile_size: ${backbone.image_size}
action_horizon: ${backbone.action_horizon}
future_offsets: ${ssl.offsets}
batch_size: 32
num_workers: 8
val_fraction: 0.1       # 0 = no validation split (e.g. a paper row on all 100 demonstrations per task)
split_seed: 0
augment: true
seed: ${seed}
pin_memory: true
cache_mb: 512.0         # per-worker budget of decoded episodes
action_mode: absolute   # absolute | delta (7 joints relative to the state at t; gripper absolute)
delta_joints: 7         # with action_mode=delta: the first 7 action dims (joints) relative to the state
state_noise_std: 0.0    # training-only Gaussian noise on the state the policy reads (raw units, rad); 0 = off
state_noise_dims: 7     # the first 7 state dims (the joints) get it, not the gripper
shear_norm: shared      # shared (one scale for the 2-channel shear map) | per_channel
tasks: null             # null = every task (one multi-task policy) | [task text, ...] (one policy per task)
stats_dir: ${paths.output_dir}
