# @package _global_
# A few steps of everything (the slow tests of tau/experiments): 1 episode per task at 32 px, 2 steps.
defaults:
  - override /data: sim
  - override /backbone: tiny
  - override /optim: quick

tags: [sim_toy]
backbone:
  image_size: 32
data:
  root: ${paths.cache_dir}/sim-toy-${data.generator.variant}
  generator:
    episodes_per_task: 1
    variant: nominal
  batch_size: 2
  val_fraction: 0.0
trainer:
  max_steps: 2
  val_check_interval: 2
  limit_val_batches: 0
  log_every_n_steps: 1
test_after_fit: false
