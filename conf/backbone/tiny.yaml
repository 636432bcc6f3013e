# Fields of tau.backbone.Pi05Config on top of the named size (tests, CI, `python train.py`).
size: tiny
image_size: 64
action_horizon: 10
attn_implementation: sdpa
gradient_checkpointing: false
loss_over_padded_dims: false
