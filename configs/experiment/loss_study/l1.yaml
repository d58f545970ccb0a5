# Loss study (thesis Table 4.2, paper Table I): PredRNN++ trained on occupancy with L1.
# python -m ogm_lightning fit --config configs/experiment/study_gpu.yaml --config configs/experiment/loss_study/l1.yaml
trainer:
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: ogm_lightning
      offline: true
      group: loss-study
      name: l1
      tags: [loss-study, l1]
model:
  heads:
    - name: occupancy
      channels: [occupancy]
      activation: identity
      loss: configs/loss/l1.yaml
