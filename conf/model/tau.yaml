_target_: tau.module.TauModule
_convert_: all
model:
  backbone: ${backbone}
  cameras: ${data.cameras}
  ablation: ${ablation}
  tactile:
    enabled: true
    token_pooling: none    # none (paper) | mean (one token per sensor)
  ssl: ${ssl}
optimizer:
  _target_: torch.optim.AdamW
  _partial_: true
  lr: ${optim.lr}
  betas: [0.9, 0.95]       # upstream π0.5 fine-tuning
  eps: 1.0e-8
  weight_decay: ${optim.weight_decay}
scheduler:
  _target_: tau.optim.warmup_cosine
  _partial_: true
  warmup_steps: ${optim.warmup_steps}
  decay_steps: ${optim.decay_steps}
  final_lr_ratio: ${optim.final_lr_ratio}
seed: ${seed}
val_num_steps: 10
