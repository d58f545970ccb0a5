# The study's settings, one place: the GPU preset and every shipped experiment file
# (configs/experiment/<set>/<row>.yaml), as `fit --config experiment/study_gpu --config
# experiment/<set>/<row> --print_config` must resolve them. tests/cli/test_study_configs.py checks every
# file against this table (and that the table lists every file); docs/study_configs.md describes
# the same rows.
#
# A set's keys are the defaults of its rows; a row states what differs:
#   world    data.synthetic.world
#   batches  batches per epoch (trainer.limit_train_batches; data.train_samples = batches x 16)
#   group    W&B group (the tags are [group, name])
#   suffix   appended to the row name for the W&B name
#   heads    per head: channels (`all`: the seven channels of ogm_lightning.channels.CHANNELS;
#            `semantic`: the six classes), activation, layers, class_balance (null: none)
#   loss     the loss of every head, as resolved (a loss file's content, or a name)
#   clamp    model.clamp_predictions (the test metrics score clamped predictions)
preset:  # experiment/study_gpu (thesis §4.1.4 / §4.2)
  num_hidden: [64, 64, 64, 64]
  filter_size: 5
  layer_norm: false
  batch_size: 16
  batches: 32
  max_epochs: 200
  lr: 1.0e-3
  lr_decay: 0.977
  context: 5
  horizon: 5
  test_horizon: 15
  group: study
reference_preset:  # experiment/study_gpu_reference, applied after experiment/study_gpu
  num_hidden: [128, 64, 64, 64]
  layer_norm: true
sets:
  toy_study:  # thesis Table 4.1
    world: toy
    batches: 16
    group: toy-study
    rows:
      l1: {loss: {name: l1}}
      ssim: {loss: {name: ssim, window_size: 11, padding: zeros, form: torchgeometry}}
      sinkhorn: {loss: {name: sinkhorn, blur: 0.01, scaling: 0.5}}
      sinkhorn_l1: {loss: {name: sinkhorn_l1, blur: 0.01, scaling: 0.5, l1_weight: 1.0}}
  loss_study:  # thesis Table 4.2
    group: loss-study
    rows:
      l1: {loss: {name: l1}}
      ssim: {loss: {name: ssim, window_size: 9, padding: zeros, form: torchgeometry}}
      sinkhorn: {loss: {name: sinkhorn, blur: 0.01, scaling: 0.5}, clamp: false}
      sinkhorn_l1: {loss: {name: sinkhorn_l1, blur: 1.0, scaling: 0.5, l1_weight: 1.0}}
      # blur 1 read in cell-index coordinates, L1 weight balancing the two gradients
      sinkhorn_l1_cells:
        loss: {name: sinkhorn_l1, blur: 1.0, scaling: 0.5, l1_weight: 100.0, coordinates: cells}
  paper_table1:  # paper Table I
    group: paper-table1
    rows:
      l1: {loss: {name: l1}}
      l2: {loss: {name: l2}}
      l1l2: {loss: {name: l1l2, lam: 1.0}}
      smooth_l1: {loss: {name: smooth_l1, delta: 1.0}}
      bce: {loss: {name: bce, logits: false, eps: 1.0e-6}, clamp: false}
      ssim: {loss: {name: ssim, window_size: 11, padding: zeros, form: torchgeometry}}
  ssim_window:  # thesis appendix B.1.1, Table B.1
    group: ssim-window
    rows:
      w7: {loss: {name: ssim, window_size: 7, padding: zeros, form: torchgeometry}}
      w9: {loss: {name: ssim, window_size: 9, padding: zeros, form: torchgeometry}}
      w11: {loss: {name: ssim, window_size: 11, padding: zeros, form: torchgeometry}}
      w13: {loss: {name: ssim, window_size: 13, padding: zeros, form: torchgeometry}}
      w15: {loss: {name: ssim, window_size: 15, padding: zeros, form: torchgeometry}}
      w127: {loss: {name: ssim, window_size: 127, padding: zeros, form: torchgeometry}}
  sinkhorn_blur:  # thesis appendix B.1.2, Table B.2
    group: sinkhorn-blur
    rows:
      sinkhorn_l1_blur1: {loss: {name: sinkhorn_l1, blur: 1.0, scaling: 0.5, l1_weight: 1.0}}
      sinkhorn_l1_blur0p1: {loss: {name: sinkhorn_l1, blur: 0.1, scaling: 0.5, l1_weight: 1.0}}
      sinkhorn_l1_blur0p01: {loss: {name: sinkhorn_l1, blur: 0.01, scaling: 0.5, l1_weight: 1.0}}
      sinkhorn_blur1: {loss: {name: sinkhorn, blur: 1.0, scaling: 0.5}, clamp: false}
      sinkhorn_blur0p01: {loss: {name: sinkhorn, blur: 0.01, scaling: 0.5}, clamp: false}
      sinkhorn_blur0p0001: {loss: {name: sinkhorn, blur: 1.0e-4, scaling: 0.5}, clamp: false}
  semantic_study:  # thesis Table 4.3: one 1x1 convolution for all seven channels
    group: semantic-study
    suffix: -semantic
    heads: [{channels: all, activation: identity, layers: 1}]
    rows:
      l1: {loss: {name: l1}}
      ssim: {loss: {name: ssim, window_size: 9, padding: zeros, form: torchgeometry}}
      sinkhorn_l1: {loss: {name: sinkhorn_l1, blur: 1.0, scaling: 0.5, l1_weight: 1.0}}
  head_ablation:  # thesis §4.3 and its future work
    group: head-ablation
    loss: l1
    rows:
      occupancy: {}
      semantic7:
        heads: [{channels: all, activation: identity, layers: 1}]
      separate:
        heads:
          - {channels: [occupancy], activation: identity, layers: 2}
          - {channels: semantic, activation: softmax, layers: 2}
      separate_balanced:
        heads:
          - {channels: [occupancy], activation: identity, layers: 2, class_balance: 0.9999}
          - {channels: semantic, activation: softmax, layers: 2, class_balance: 0.9999}
defaults:  # of every set
  world: evidential
  batches: 32
  suffix: ""
  heads: [{channels: [occupancy], activation: identity, layers: 1}]
  clamp: true
