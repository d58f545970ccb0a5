# Toy study (thesis §4.1.4, Table 4.1): the synthetic parked-car world, SSIM 9x9; 16 batches of 16 per epoch.
# python -m ogm_lightning fit --config configs/experiment/study_gpu.yaml --config configs/experiment/toy_study/ssim.yaml
trainer:
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: ogm_lightning
      offline: true
      group: toy-study
      name: ssim
      tags: [toy-study, ssim]
  limit_train_batches: 16
model:
  heads:
    - name: occupancy
      channels: [occupancy]
      activation: identity
      loss: configs/loss/ssim.yaml
data:
  synthetic:
    world: toy
