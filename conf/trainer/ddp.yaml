# Data-parallel on all GPUs of a node; on CPU: trainer=ddp trainer.accelerator=cpu trainer.devices=2
defaults:
  - gpu

devices: auto
strategy:
  _target_: lightning.pytorch.strategies.DDPStrategy
  process_group_backend: null     # nccl on GPU; gloo is picked automatically on CPU
  find_unused_parameters: false
