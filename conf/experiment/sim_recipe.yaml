# @package _global_
# The CPU-scale recipe for TacAura-Sim (ours; README "Results in TacAura-Sim"): what
# `python -m tau.experiments <study>` trains at scale=cpu, and the ladder's reference run.
#   python train.py experiment=sim_recipe [model=... ablation=... backbone.init=BASE]
# Each value is one lever of the learnability ladder (results/sim/ladder/): the data set's framing and
# randomization, its size and resolution, the training length.
defaults:
  - override /data: sim
  - override /backbone: tiny
  - override /optim: quick

tags: [sim_recipe]
backbone:
  image_size: 96
data:
  # one cached set per collection setting (re-collected only when these change)
  root: ${paths.cache_dir}/sim-${data.generator.camera_preset}-${data.generator.randomization}-${backbone.image_size}px-${data.generator.episodes_per_task}ep-${data.generator.variant}${tau_dart_suffix:${data.generator.dart_std}}
  generator:
    episodes_per_task: 100           # the paper's 100 demonstrations per task
    camera_preset: close
    randomization: moderate          # the paper evaluates under moderate randomization; the data set matches it
    variant: nominal
    workers: 2                       # collection processes (the set does not depend on it)
  cache_mb: 6000                     # every decoded episode stays in memory (100 x 4 tasks at 96 px: ~3.2 GB)
trainer:
  max_steps: 3000
  val_check_interval: 1000
  limit_val_batches: 8
