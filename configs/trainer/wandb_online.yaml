# Stream to the W&B server while training (needs network and `wandb login`). Offline runs (the
# default) can be uploaded later instead: wandb sync <run_dir>/wandb/offline-run-*
# Use: python -m ogm_lightning fit --config configs/trainer/wandb_online.yaml \
#        --trainer.logger.init_args.entity=<team> --trainer.logger.init_args.tags=[l1,baseline]
trainer:
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: ogm_lightning
      offline: false
      group: default
