# Loss study (thesis Table 4.2, paper Table I): PredRNN++ trained on occupancy with BCE.
# python -m ogm_lightning fit --config configs/experiment/study_gpu.yaml --config configs/experiment/loss_study/bce.yaml
trainer:
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: ogm_lightning
      offline: true
      group: loss-study
      name: bce
      tags: [loss-study, bce]
model:
  heads:
    - name: occupancy
      channels: [occupancy]
      activation: sigmoid
      loss: configs/loss/bce.yaml
