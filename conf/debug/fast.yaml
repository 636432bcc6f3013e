# @package _global_
# python train.py debug=fast : a handful of steps, everything exercised once.
trainer:
  max_steps: 6
  val_check_interval: 3
  limit_val_batches: 1
  log_every_n_steps: 1
callbacks:
  model_checkpoint:
    every_n_train_steps: 3
