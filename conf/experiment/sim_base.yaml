# @package _global_
# The multi-task π0.5 base at the CPU scale (ours), as the paper starts from pretrained π0.5: the four
# tasks and their variants (nominal + unseen objects + distractors, object/distractor set 1 only), no touch.
#   python -m tau.experiments base      (= python train.py experiment=sim_base ablation=no_tactile)
# The studies fine-tune from it with backbone.init=<its checkpoints/last>.
defaults:
  - sim_recipe

tags: [sim_base]
data:
  generator:
    episodes_per_task: 50            # per task and variant: 600 episodes in all
    variant: nominal,unseen_objects,distractors
trainer:
  max_steps: 12000                   # the 90-minute budget of the base on the 2-core machine
  val_check_interval: 2000
