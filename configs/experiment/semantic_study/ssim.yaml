# thesis Table 4.3 (§4.3), row: SSIM Semantic, N = M = 9, on all seven channels (compare experiment/loss_study/ssim).
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/semantic_study/ssim
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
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
