# Loss study (thesis Table 4.2, paper Table I): PredRNN++ trained on occupancy with BCE.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/loss_study/bce
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset's loss.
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
