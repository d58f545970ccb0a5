# thesis Table B.1 (appendix B.1.1), row: SSIM, N = M = 9.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/ssim_window/w9
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
trainer:
  logger:
    init_args:
      group: ssim-window
      name: w9
      tags: [ssim-window, w9]
model:
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    loss: loss/ssim  # configs/loss/ssim.yaml
