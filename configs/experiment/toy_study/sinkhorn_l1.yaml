# Toy study (thesis §4.1.4, Table 4.1): the synthetic parked-car world, Sinkhorn + L1, blur 1; 16 batches of 16 per epoch.
# python -m ogm_lightning fit --config configs/experiment/study_gpu.yaml --config configs/experiment/toy_study/sinkhorn_l1.yaml
trainer:
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: ogm_lightning
      offline: true
      group: toy-study
      name: sinkhorn_l1
      tags: [toy-study, sinkhorn_l1]
  limit_train_batches: 16
model:
  heads:
    - name: occupancy
      channels: [occupancy]
      activation: identity
      loss: configs/loss/sinkhorn_l1.yaml
data:
  synthetic:
    world: toy
