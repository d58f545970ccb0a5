# Toy study (thesis §4.1.4, Table 4.1): the synthetic parked-car world, SSIM 9x9; 16 batches of 16 per epoch.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/toy_study/ssim
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset's loss.
trainer:
  limit_train_batches: 16
  logger:
    init_args:
      group: toy-study
      name: ssim
      tags: [toy-study, ssim]
model:
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    loss: loss/ssim  # configs/loss/ssim.yaml
data:
  synthetic:
    world: toy
