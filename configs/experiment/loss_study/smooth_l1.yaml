# Loss study (thesis Table 4.2, paper Table I): PredRNN++ trained on occupancy with SmoothL1.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/loss_study/smooth_l1
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset's loss.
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
