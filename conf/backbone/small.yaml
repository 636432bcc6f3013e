# Fields of tau.backbone.Pi05Config on top of the named size (CPU experiments).
size: small
image_size: 112
action_horizon: 10
attn_implementation: sdpa
gradient_checkpointing: false
loss_over_padded_dims: false
