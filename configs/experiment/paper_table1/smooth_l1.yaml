# paper Table I, row: SmoothL1, delta = 1.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/paper_table1/smooth_l1
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
trainer:
  logger:
    init_args:
      group: paper-table1
      name: smooth_l1
      tags: [paper-table1, smooth_l1]
model:
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    loss: loss/smooth_l1  # configs/loss/smooth_l1.yaml
