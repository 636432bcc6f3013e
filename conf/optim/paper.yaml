# The τ paper's recipe (Sec. 4.1): 30k steps, cosine with 10k warmup, peak 5e-5.
lr: 5.0e-5
weight_decay: 1.0e-10
warmup_steps: 10000
decay_steps: 30000
final_lr_ratio: 0.1
