# thesis Table B.2 (appendix B.1.2), row: Sinkhorn + L1, eps (blur) 1.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/sinkhorn_blur/sinkhorn_l1_blur1
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
trainer:
  logger:
    init_args:
      group: sinkhorn-blur
      name: sinkhorn_l1_blur1
      tags: [sinkhorn-blur, sinkhorn_l1_blur1]
model:
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    loss: loss/sinkhorn_l1  # configs/loss/sinkhorn_l1.yaml
