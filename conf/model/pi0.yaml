# π0 (tau/models/pi0): π0.5's reading of the τ sample with π0's backbone (state token in the suffix,
# action-time MLP, 48 prompt tokens). Needs a π0 backbone: `model=pi0 backbone=pi0`
# (at a small size: backbone=tiny backbone.arch=pi0 backbone.state_encoding=suffix).
defaults:
  - /model_schema/pi0@_here_
  - _self_

_target_: tau.models.pi0.Pi0
backbone: ${backbone}
cameras: ${data.cameras}
