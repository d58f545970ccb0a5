# Loss study (thesis Table 4.2, paper Table I): PredRNN++ trained on occupancy with Sinkhorn, blur 0.01.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/loss_study/sinkhorn
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset's loss.
trainer:
  logger:
    init_args:
      group: loss-study
      name: sinkhorn
      tags: [loss-study, sinkhorn]
model:
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    loss: loss/sinkhorn  # configs/loss/sinkhorn.yaml
