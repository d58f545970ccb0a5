# Log scalars to <run_dir>/csv/version_N/metrics.csv instead of W&B (no media logger: the visual
# callbacks still write their files under <run_dir>/media).
# Use: python -m ogm_lightning fit --config configs/trainer/csv.yaml
trainer:
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: .  # replaced by the run directory
      name: csv
