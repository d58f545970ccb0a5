# Multi-task study (thesis §4.3, Table 4.3): occupancy + six semantic channels from one 1x1
# convolution, all seven trained with SSIM 9x9. Compare with configs/experiment/loss_study/ssim.yaml.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/semantic_study/ssim
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset's loss.
trainer:
  logger:
    init_args:
      group: semantic-study
      name: ssim-semantic
      tags: [semantic-study, ssim-semantic]
model:
  heads:
    preset: study_semantic  # configs/heads/study_semantic.yaml
    loss: loss/ssim  # configs/loss/ssim.yaml
