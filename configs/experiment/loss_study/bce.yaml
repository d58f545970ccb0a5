# thesis Table 4.2 (§4.2), row: not a Table 4.2 row: BCE on a sigmoid head (paper Table I's reading: experiment/paper_table1/bce).
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/loss_study/bce
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
trainer:
  logger:
    init_args:
      group: loss-study
      name: bce
      tags: [loss-study, bce]
model:
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    activation: sigmoid
    loss: loss/bce  # configs/loss/bce.yaml
