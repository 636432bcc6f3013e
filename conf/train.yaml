# τ training entry point: `python train.py [overrides]`. One group per object a run builds.
# Defaults order: experiment -> local -> debug, so debug always wins; the command line wins over all.
defaults:
  - _self_
  - paths: default
  - hydra: default
  - backbone: tiny
  - model: tau
  - optim: quick
  - data: sim
  - trainer: cpu
  - logger: csv
  - callbacks: default
  - experiment: null
  - optional local: default
  - debug: null

task_name: train
tags: []
seed: 0
# paper Table 2: full | no_action_seq | no_ssl | no_tactile (= π0.5)
ablation: full
# The JEPA-style predictive branch (paper Sec. 3.1-3.2); see tau/ssl.py for every field.
ssl:
  enabled: true
  view: wrist            # wrist | front | dual (paper Table 1: τ-Wrist / τ-Front / τ-DualView)
  weight: 0.3            # λ, Eq. 10
  offsets: [3, 6, 9]     # Δk in frames at 10 Hz; must fit inside backbone.action_horizon
  w_min: 0.2             # Eq. 8
  w_max: 5.0             # Eq. 8
  delta: 1.0e-6          # δ, Eqs. 8-9
  use_action_tokens: true
  num_action_tokens: 1
  action_encoder_hidden: null  # null = the language-model width
  predictor_hidden: null       # null = the language-model width
  latent_grid: 1         # 1 = visual latent pooled over patches; patches-per-side = per-token targets
  target_encoder: frozen # frozen copy of the initial vision tower (cacheable) | online (sg of the live tower)
  cache_targets: false
  fusion: pool_concat    # pool_concat | flatten
  view_combine: separate # separate | concat (dual view)
  cbar_mode: pooled      # pooled | per_offset
# null = fresh; "last" = resume this run, or the newest earlier run of the same command; or a path
ckpt_path: null
train: true
test_after_fit: true
optimized_metric: val/action_mse
