# EMA weights (upstream π0.5: 0.99-0.999); validation and checkpoints use the averaged weights.
defaults:
  - default

ema:
  _target_: lightning.pytorch.callbacks.EMAWeightAveraging
  decay: 0.999
