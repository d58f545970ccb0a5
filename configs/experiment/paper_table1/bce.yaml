# paper Table I, row: BCE on the raw (identity) output, probabilities clamped to [eps, 1 - eps]
# inside the loss (paper appendix D).
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/paper_table1/bce
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
# model.clamp_predictions false: the study's MSE for this row is far above 1, which only
# unbounded, unclamped outputs give, so the test metrics score the raw head outputs.
trainer:
  logger:
    init_args:
      group: paper-table1
      name: bce
      tags: [paper-table1, bce]
model:
  clamp_predictions: false
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    loss: loss/bce  # configs/loss/bce.yaml
