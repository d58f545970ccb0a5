# head ablation (thesis §4.3 and its future work), row: occupancy only (one 1x1 convolution), L1.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/head_ablation/occupancy
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset.
trainer:
  logger:
    init_args:
      group: head-ablation
      name: occupancy
      tags: [head-ablation, occupancy]
model:
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
