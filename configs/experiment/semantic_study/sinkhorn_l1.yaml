# thesis Table 4.3 (§4.3), row: Sinkhorn-L1 Semantic, blur 1, on all seven channels
# (compare experiment/loss_study/sinkhorn_l1).
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/semantic_study/sinkhorn_l1
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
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
