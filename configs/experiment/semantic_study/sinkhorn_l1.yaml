# Multi-task study (thesis §4.3, Table 4.3): occupancy + six semantic channels from one 1x1
# convolution, all seven trained with Sinkhorn + L1, blur 1. Compare with configs/experiment/loss_study/sinkhorn_l1.yaml.
# python -m ogm_lightning fit --config configs/experiment/study_gpu.yaml --config configs/experiment/semantic_study/sinkhorn_l1.yaml
trainer:
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: ogm_lightning
      offline: true
      group: semantic-study
      name: sinkhorn_l1-semantic
      tags: [semantic-study, sinkhorn_l1-semantic]
model:
  heads:
    - name: evidential_semantic
      channels: [occupancy, free, vehicle, pedestrian, cyclist, static, unknown]
      activation: identity
      loss: configs/loss/sinkhorn_l1.yaml
