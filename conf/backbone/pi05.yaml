# The reference π0.5: SigLIP So400m/14 at 224 px + Gemma 2B + Gemma 300M action expert.
size: pi05
image_size: 224
action_horizon: 10
state_encoding: text       # the reference: the state bins in the prompt
max_token_len: 200
attn_implementation: sdpa
gradient_checkpointing: true
loss_over_padded_dims: false
