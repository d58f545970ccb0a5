# thesis Table 4.2 (§4.2), row: not a Table 4.2 row: SmoothL1 under the thesis settings (paper Table I: experiment/paper_table1/smooth_l1).
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/loss_study/smooth_l1
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
trainer:
  logger:
    init_args:
      group: loss-study
      name: smooth_l1
      tags: [loss-study, smooth_l1]
model:
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    loss: loss/smooth_l1  # configs/loss/smooth_l1.yaml
