# thesis Table 4.2 (§4.2), row: Sinkhorn + L1, blur 1 read in cell-index coordinates (not the study's
# default reading, see docs/study_configs.md), L1 weight balancing the two gradients.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/loss_study/sinkhorn_l1_cells
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset and its loss.
trainer:
  logger:
    init_args:
      group: loss-study
      name: sinkhorn_l1_cells
      tags: [loss-study, sinkhorn_l1_cells]
model:
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    loss: loss/sinkhorn_l1_cells  # configs/loss/sinkhorn_l1_cells.yaml
