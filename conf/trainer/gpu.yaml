defaults:
  - default

accelerator: gpu
devices: 1
precision: bf16-mixed
max_steps: 30000
val_check_interval: 1000
limit_val_batches: 20
log_every_n_steps: 50
