# The reference π0 size (tau.backbone.config.SIZES["pi0"]: π0.5's SigLIP + Gemma 2B + Gemma 300M, a plain
# RMSNorm expert, the state as a suffix token, max_token_len 48), with gradient checkpointing for memory (ours).
defaults:
  - /backbone_size/pi0@_here_
  - _self_

gradient_checkpointing: true
