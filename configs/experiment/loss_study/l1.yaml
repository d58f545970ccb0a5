# thesis Table 4.2 (§4.2), row: L1.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/loss_study/l1
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
trainer:
  logger:
    init_args:
      group: loss-study
      name: l1
      tags: [loss-study, l1]
model:
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    loss: loss/l1  # configs/loss/l1.yaml
