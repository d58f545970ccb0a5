# Search for a CPU default that beats Persistence: the default model (PredRNN++ [16, 16], filter
# 3, patch 4, L1) with an anchored output (docs/output_modes.md), shortened to 8 epochs of 16
# batches of 8 = 128 optimiser steps with scheduled sampling 1 -> 0 over 90 steps, as
# configs/ablation/default-search.yaml (whose `base` row is today's direct output at the same
# length). Tested 5 -> 5 and 5 -> 15 on test_long (last.ckpt) with Persistence beside each run.
#
#   python -m ogm_lightning ablate configs/ablation/anchored-search.yaml
out: runs/ablation/anchored-search
baseline: residual
args:
  trainer.max_epochs: 8
  trainer.limit_train_batches: 16
  trainer.limit_val_batches: 2
  trainer.logger: false
  model.sampling.decay_steps: 90
  model.lr: 0.003
  # the settings these runs had, pinned against later changes of configs/default.yaml: L1 on an
  # identity occupancy head, teacher forcing decaying from 1 to 0
  model.heads: [{name: occupancy, channels: [occupancy], activation: identity, loss: l1}]
  model.sampling.start: 1.0
  model.sampling.end: 0.0
  # the warp these runs had: a learned object flow, bilinear resampling
  model.object_flow: true
  model.output_resample: bilinear
runs:
  - name: residual
    args: {model.output: residual, model.output_bound: gated}
  - name: warp
    args: {model.output: warp, model.output_bound: gated}
  - name: warp_lr1e-2
    args: {model.output: warp, model.output_bound: gated, model.lr: 0.01}
  - name: warp_change4     # change-focused loss weighting, 1 + 4 |target - last observed frame|
    args:
      model.output: warp
      model.output_bound: gated
      model.heads:
        - {name: occupancy, channels: [occupancy], activation: identity, loss: l1, change_weight: 4.0}
  - name: warp_ssim_l1     # SSIM (window 9) + L1, as default-search's lr1e-2_ssim_l1: does a structural term keep objects sharp?
    args:
      model.output: warp
      model.output_bound: gated
      model.heads:
        - {name: occupancy, channels: [occupancy], activation: identity, loss: {ssim: {weight: 1.0, window_size: 9, form: half}, l1: {weight: 1.0}}}
