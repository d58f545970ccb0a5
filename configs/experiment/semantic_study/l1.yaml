# thesis Table 4.3 (§4.3), row: L1 Semantic: occupancy + six semantic channels from one 1x1 convolution,
# all seven trained with L1 (compare experiment/loss_study/l1).
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/semantic_study/l1
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
trainer:
  logger:
    init_args:
      group: semantic-study
      name: l1-semantic
      tags: [semantic-study, l1-semantic]
model:
  heads:
    preset: study_semantic  # configs/heads/study_semantic.yaml
    loss: loss/l1  # configs/loss/l1.yaml
