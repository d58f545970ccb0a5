# Loss study (thesis Table 4.2, paper Table I): PredRNN++ trained on occupancy with Sinkhorn + L1, blur 1.
# python -m ogm_lightning fit --config configs/experiment/study_gpu.yaml --config configs/experiment/loss_study/sinkhorn_l1.yaml
trainer:
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: ogm_lightning
      offline: true
      group: loss-study
      name: sinkhorn_l1
      tags: [loss-study, sinkhorn_l1]
model:
  heads:
    - name: occupancy
      channels: [occupancy]
      activation: identity
      loss: configs/loss/sinkhorn_l1.yaml
