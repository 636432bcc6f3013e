# Fully sharded training of the 2B π0.5 (+ τ): parameters, gradients and optimizer state sharded
# across GPUs, each Gemma/SigLIP layer one FSDP unit with activation checkpointing, bf16 compute.
# python train.py experiment=tau_wrist trainer=fsdp trainer.devices=8
defaults:
  - gpu

devices: auto
strategy:
  _target_: lightning.pytorch.strategies.FSDPStrategy
  sharding_strategy: FULL_SHARD
  auto_wrap_policy:
    _target_: tau.distributed.fsdp_layer_classes
  activation_checkpointing_policy:
    _target_: tau.distributed.fsdp_layer_classes
  state_dict_type: sharded
  limit_all_gathers: true
