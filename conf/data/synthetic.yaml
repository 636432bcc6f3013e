# `data=synthetic`: the numpy simulator's procedurally generated TacAura-like data set (no MuJoCo),
# made on first use and cached (regenerated when its parameters change). Like data=sim, a `data.root`
# that is neither empty nor a set this generator made is refused. Every field: TacAuraDataConfig.
_target_: datamodules.TacAuraDataModule
_convert_: all
root: ${paths.cache_dir}/synthetic-v1
generator:
  _target_: datamodules.synthetic.ensure_dataset
  _partial_: true
  episodes: 40
  seed: 0
  image_size: ${backbone.image_size}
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
tasks: null             # null = every task (one multi-task policy) | [task text, ...]
stats_dir: ${paths.output_dir}
