# TensorBoard instead of W&B (needs `pip install tensorboard`); images go to add_image, tables to
# add_text. View with: tensorboard --logdir <run_dir>/tensorboard
# Use: python -m ogm_lightning fit --config configs/trainer/tensorboard.yaml
trainer:
  logger:
    class_path: lightning.pytorch.loggers.TensorBoardLogger
    init_args:
      save_dir: .  # replaced by the run directory
      name: tensorboard
