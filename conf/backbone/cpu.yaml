# The registered size `cpu` of tau.backbone.config.SIZES (between tiny and small; the ladder's width rung).
defaults:
  - /backbone_size/cpu@_here_
  - _self_
