# thesis Table 4.2 (§4.2), row: SSIM, N = M = 9.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/loss_study/ssim
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
trainer:
  logger:
    init_args:
      group: loss-study
      name: ssim
      tags: [loss-study, ssim]
model:
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    loss: loss/ssim  # configs/loss/ssim.yaml
