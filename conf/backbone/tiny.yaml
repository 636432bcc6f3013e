# Fields of tau.backbone.Pi05Config on top of the named size (tests, CI, `python train.py`).
size: tiny
image_size: 64
action_horizon: 10
# continuous: the state as one projected prefix token (from-scratch models cannot read numbers);
# text: the reference prompt with the 256 state bins (then max_token_len: 128)
state_encoding: continuous
max_token_len: 64
attn_implementation: sdpa
gradient_checkpointing: false
loss_over_padded_dims: false
