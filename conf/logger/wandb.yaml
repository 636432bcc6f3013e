# Offline by default (no account, no network). To sync: logger.wandb.offline=false (and `wandb login`).
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  save_dir: ${paths.output_dir}
  project: tau
  name: null
  offline: true
  log_model: false
  tags: ${tags}
