# CPU-sized default: a small PredRNN++ on the built-in synthetic world, a few minutes on 2 cores.
# It moves the last observed frame once per horizon by the ego's motion (from the data set's ego
# poses), with nearest-cell resampling, and learns a bounded correction for what appears, moves and
# vanishes (model.output: warp, object_flow: false; untrained it is the ego-motion baseline;
# docs/output_modes.md). The correction is trained with L2 and the occupied-vs-free balance of
# beta 0.9999999 (occupied cells weigh 6.8 times free ones on this data set), closed loop
# (sampling.start 0: the model always sees its own predictions, as at test time), at lr 3e-4 for
# 6 epochs. Why these and not L1 or a learned object flow: docs/results/default_warp.md.
# The data set carries the true flow (synthetic.flow), so the test's occupancy-flow table has EPE.
# The study presets (experiment/study_gpu*) set output: direct.
# Loaded automatically by `python -m ogm_lightning fit|validate|test|predict`, followed by
# backbone/predrnnpp_cpu.yaml (the network: model.backbone) and trainer/callbacks.yaml (the one home
# of the callbacks list); any --config or --key value given on the command line overrides them.
# GPU preset: experiment/study_gpu. How configs compose: docs/configs.md.
seed_everything: 0
trainer:
  accelerator: auto
  devices: 1
  max_epochs: 6
  log_every_n_steps: 10
  gradient_clip_val: 1.0
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: ogm_lightning
      offline: true
      group: default
model:
  heads:
    - name: occupancy
      channels: [occupancy]
      activation: identity
      loss: l2
      class_balance: 0.9999999
  sampling:
    mode: linear
    start: 0.0
    end: 0.0
    decay_steps: 400
  output: warp
  output_bound: gated
  output_resample: nearest
  object_flow: false
  lr: 0.0003
  lr_decay: 0.977
  loss_frames: all
data:
  context: 5
  horizon: 5
  test_horizon: 15
  batch_size: 8
  num_workers: 0
  input_channels: [occupancy]
  synthetic:
    world: evidential
    flow: true
    train: 300
    val: 40
    test: 100
    test_long: 100
    seed: 0
