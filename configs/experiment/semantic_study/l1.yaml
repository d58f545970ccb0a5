# Multi-task study (thesis §4.3, Table 4.3): occupancy + six semantic channels from one 1x1
# convolution, all seven trained with L1. Compare with configs/experiment/loss_study/l1.yaml.
# python -m ogm_lightning fit --config configs/experiment/study_gpu.yaml --config configs/experiment/semantic_study/l1.yaml
trainer:
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: ogm_lightning
      offline: true
      group: semantic-study
      name: l1-semantic
      tags: [semantic-study, l1-semantic]
model:
  heads:
    - name: evidential_semantic
      channels: [occupancy, free, vehicle, pedestrian, cyclist, static, unknown]
      activation: identity
      loss: configs/loss/l1.yaml
