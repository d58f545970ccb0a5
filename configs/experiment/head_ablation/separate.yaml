# head ablation (thesis §4.3 and its future work), row: separate occupancy and semantic heads
# (2 layers of 32; softmax over the six classes), L1.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/head_ablation/separate
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset.
trainer:
  logger:
    init_args:
      group: head-ablation
      name: separate
      tags: [head-ablation, separate]
model:
  heads:
    preset: separate  # configs/heads/separate.yaml
