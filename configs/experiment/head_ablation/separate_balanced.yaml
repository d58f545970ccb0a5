# head ablation (thesis §4.3 and its future work), row: separate heads + class balance (Cui et al. 2019, beta 0.9999), L1.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/head_ablation/separate_balanced
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset.
trainer:
  logger:
    init_args:
      group: head-ablation
      name: separate_balanced
      tags: [head-ablation, separate_balanced]
model:
  heads:
    preset: separate_balanced  # configs/heads/separate_balanced.yaml
