# paper Table I, row: L2.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/paper_table1/l2
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
trainer:
  logger:
    init_args:
      group: paper-table1
      name: l2
      tags: [paper-table1, l2]
model:
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    loss: loss/l2  # configs/loss/l2.yaml
