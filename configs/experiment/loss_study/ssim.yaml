# Loss study (thesis Table 4.2, paper Table I): PredRNN++ trained on occupancy with SSIM 9x9.
# python -m ogm_lightning fit --config configs/experiment/study_gpu.yaml --config configs/experiment/loss_study/ssim.yaml
trainer:
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: ogm_lightning
      offline: true
      group: loss-study
      name: ssim
      tags: [loss-study, ssim]
model:
  heads:
    - name: occupancy
      channels: [occupancy]
      activation: identity
      loss: configs/loss/ssim.yaml
