# @package _global_
# The studies at the paper's scale on one GPU (the paper: π0.5, 100 demonstrations per task, 30k steps,
# bf16). Not calibrated here: no GPU was available (README). `backbone=small` at 224 px trains from the
# base; for the reference 2B model use `backbone=pi05 backbone.init=<π0.5 weights> backbone.tokenizer_path=...`.
#   python -m tau.experiments table2 scale=gpu
defaults:
  - override /data: sim
  - override /backbone: small
  - override /optim: paper
  - override /trainer: gpu

tags: [sim_gpu]
backbone:
  image_size: 224
data:
  root: ${paths.cache_dir}/sim-${data.generator.camera_preset}-${data.generator.randomization}-${backbone.image_size}px-${data.generator.episodes_per_task}ep-${data.generator.variant}${tau_dart_suffix:${data.generator.dart_std}}
  generator:
    episodes_per_task: 100
    camera_preset: close
    randomization: moderate
    variant: nominal
  batch_size: 32                     # upstream openpi's default
  num_workers: 8
  cache_mb: 16000
