# thesis Table 4.2 (§4.2), row: Sinkhorn + L1, eps (blur) 1 (unit-square coordinates).
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/loss_study/sinkhorn_l1
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
trainer:
  logger:
    init_args:
      group: loss-study
      name: sinkhorn_l1
      tags: [loss-study, sinkhorn_l1]
model:
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    loss: loss/sinkhorn_l1  # configs/loss/sinkhorn_l1.yaml
