# Search for a CPU-sized default that is not worse than Persistence
# (docs/results/default_search.md).
#
#   python -m ogm_lightning ablate configs/ablation/default-search.yaml          # run + table
#   python -m ogm_lightning ablate configs/ablation/default-search.yaml --print_only true  # commands only
#
# Every run is configs/default.yaml with one or two factors changed, shortened to 8 epochs of 16
# batches of 8 (128 optimiser steps instead of the default's 15 x 38 = 570) so that six runs fit a
# shared 2-core machine; the linear scheduled sampling is scaled with it (1 -> 0 over 90 steps, as
# the default's 400 of 570: closed loop for the last ~30 % of training). Tested 5 -> 5 and 5 -> 15
# on test_long (last.ckpt) with Persistence next to each model. Results: docs/results/default_search.md.
out: runs/ablation/default-search
baseline: base
args:
  model.output: direct  # the study's output and lr (configs/default.yaml's warp runs at 3e-3)
  model.lr: 0.001
  trainer.max_epochs: 8
  trainer.limit_train_batches: 16
  trainer.limit_val_batches: 2
  model.sampling.decay_steps: 90
  # the settings these runs had, pinned against later changes of configs/default.yaml: L1 on an
  # identity occupancy head, teacher forcing decaying from 1 to 0
  model.heads: [{name: occupancy, channels: [occupancy], activation: identity, loss: l1}]
  model.sampling.start: 1.0
  model.sampling.end: 0.0
runs:
  - name: base            # today's default values (lr 1e-3, L1, identity head)
  - name: lr1e-2
    args: {model.lr: 0.01}
  - name: lr3e-3
    args: {model.lr: 0.003}
  - name: lr1e-2_ssim_l1
    args:
      model.lr: 0.01
      model.heads:
        - {name: occupancy, channels: [occupancy], activation: identity, loss: {ssim: {weight: 1.0, window_size: 9, form: half}, l1: {weight: 1.0}}}
  - name: lr1e-2_ssim
    args:
      model.lr: 0.01
      model.heads:
        - {name: occupancy, channels: [occupancy], activation: identity, loss: {name: ssim, window_size: 9, form: half}}
  - name: lr1e-2_balanced  # class-balanced L1, occupied vs free (Cui et al.); the train split has
    # ~10^6 occupied and ~10^7 free cells, so beta = 1 - 1e-7 (0.9999 would weight both alike)
    args:
      model.lr: 0.01
      model.heads:
        - {name: occupancy, channels: [occupancy], activation: identity, loss: l1, class_balance: 0.9999999}
