# @package _global_
# The multi-task π0.5 base at the paper's scale (GPU; not run here): four tasks x (nominal, unseen objects,
# distractors), no touch. `python -m tau.experiments base scale=gpu`.
defaults:
  - sim_gpu

tags: [sim_gpu_base]
data:
  generator:
    episodes_per_task: 100
    variant: nominal,unseen_objects,distractors
trainer:
  max_steps: 30000
