# thesis Table 4.2 (§4.2), row: not a Table 4.2 row: L2 under the thesis settings (paper Table I: experiment/paper_table1/l2).
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/loss_study/l2
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
trainer:
  logger:
    init_args:
      group: loss-study
      name: l2
      tags: [loss-study, l2]
model:
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    loss: loss/l2  # configs/loss/l2.yaml
