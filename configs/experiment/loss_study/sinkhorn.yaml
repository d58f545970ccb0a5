# Loss study (thesis Table 4.2, paper Table I): PredRNN++ trained on occupancy with Sinkhorn, blur 0.01.
# python -m ogm_lightning fit --config configs/experiment/study_gpu.yaml --config configs/experiment/loss_study/sinkhorn.yaml
trainer:
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: ogm_lightning
      offline: true
      group: loss-study
      name: sinkhorn
      tags: [loss-study, sinkhorn]
model:
  heads:
    - name: occupancy
      channels: [occupancy]
      activation: identity
      loss: configs/loss/sinkhorn.yaml
