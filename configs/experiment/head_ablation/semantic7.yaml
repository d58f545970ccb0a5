# head ablation (thesis §4.3 and its future work), row: + all six classes: one 7-channel 1x1 convolution
# (the study's multi-task net), L1.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/head_ablation/semantic7
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset.
trainer:
  logger:
    init_args:
      group: head-ablation
      name: semantic7
      tags: [head-ablation, semantic7]
model:
  heads:
    preset: study_semantic  # configs/heads/study_semantic.yaml
