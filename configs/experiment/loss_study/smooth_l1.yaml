# Loss study (thesis Table 4.2, paper Table I): PredRNN++ trained on occupancy with SmoothL1.
# python -m ogm_lightning fit --config configs/experiment/study_gpu.yaml --config configs/experiment/loss_study/smooth_l1.yaml
trainer:
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: ogm_lightning
      offline: true
      group: loss-study
      name: smooth_l1
      tags: [loss-study, smooth_l1]
model:
  heads:
    - name: occupancy
      channels: [occupancy]
      activation: identity
      loss: configs/loss/smooth_l1.yaml
