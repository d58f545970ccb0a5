# thesis Table 4.2 (§4.2), row: Sinkhorn, eps (blur) 0.01.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/loss_study/sinkhorn
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
# model.clamp_predictions false: the study's MSE for this row is far above 1, which only
# unbounded, unclamped outputs give, so the test metrics score the raw head outputs.
trainer:
  logger:
    init_args:
      group: loss-study
      name: sinkhorn
      tags: [loss-study, sinkhorn]
model:
  clamp_predictions: false
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    loss: loss/sinkhorn  # configs/loss/sinkhorn.yaml
