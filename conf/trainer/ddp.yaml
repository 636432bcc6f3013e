# Data-parallel on all GPUs of a node; on CPU: trainer=ddp trainer.accelerator=cpu trainer.devices=2
defaults:
  - gpu

devices: auto
strategy:
  _target_: lightning.pytorch.strategies.DDPStrategy
  process_group_backend: null     # nccl on GPU; gloo is picked automatically on CPU
  # The VLM's last-layer MLP and final norm never reach the action loss (the expert reads only the
  # prefix keys/values), so DDP must expect parameters without gradients.
  find_unused_parameters: true
