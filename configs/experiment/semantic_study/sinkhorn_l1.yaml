# Multi-task study (thesis §4.3, Table 4.3): occupancy + six semantic channels from one 1x1
# convolution, all seven trained with Sinkhorn + L1, blur 1. Compare with configs/experiment/loss_study/sinkhorn_l1.yaml.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/semantic_study/sinkhorn_l1
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset's loss.
trainer:
  logger:
    init_args:
      group: semantic-study
      name: sinkhorn_l1-semantic
      tags: [semantic-study, sinkhorn_l1-semantic]
model:
  heads:
    preset: study_semantic  # configs/heads/study_semantic.yaml
    loss: loss/sinkhorn_l1  # configs/loss/sinkhorn_l1.yaml
