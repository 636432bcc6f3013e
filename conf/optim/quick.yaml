# Short runs of tiny/small models on CPU: higher peak, short warmup, decay over the run.
lr: 1.0e-3
weight_decay: 1.0e-10
warmup_steps: 30
decay_steps: ${trainer.max_steps}
final_lr_ratio: 0.1
