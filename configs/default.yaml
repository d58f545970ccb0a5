# CPU-sized default: a small PredRNN++ on the built-in synthetic world, a few minutes on 2 cores.
# Loaded automatically by `python -m ogm_lightning fit|validate|test|predict`; any --config or
# --key value given on the command line overrides it. GPU preset: configs/experiment/study_gpu.yaml.
seed_everything: 0
trainer:
  accelerator: auto
  devices: 1
  max_epochs: 15
  log_every_n_steps: 10
  gradient_clip_val: 1.0
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      project: ogm_lightning
      offline: true
      group: default
  callbacks:
    # inputs, then GT and prediction for future steps 1, 3, 6, ... (and the last), every epoch;
    # GT objects outlined on the prediction: green kept, red lost (the object-recall rule)
    - class_path: callbacks.PredictionGrid
      init_args:
        every_n_epochs: 1
        num_sequences: 4
        split: val
        seed: 0
        channel: occupancy
        every: 3
        objects: true
    # the same layout as one RGB semantic map; `skip` keeps this list usable for occupancy-only
    # heads (set on_missing: error to insist on semantic heads)
    - class_path: callbacks.SemanticMaps
      init_args:
        every_n_epochs: 1
        num_sequences: 4
        split: val
        seed: 0
        mode: argmax
        on_missing: skip
    # GIF of GT beside prediction over context + test_horizon frames of the long test split
    - class_path: callbacks.RolloutVideo
      init_args:
        num_sequences: 2
        seed: 0
        channel: occupancy
        fps: 2.0
        at_fit_end: true
        at_test_end: true
    # metric vs prediction step per channel: quick evaluation at fit end, full test metrics at test end
    - class_path: callbacks.HorizonCurves
      init_args:
        at_fit_end: true
        at_test_end: true
        max_sequences: 32  # fit-end evaluation: at most this many long-test sequences
        seed: 0
    # calibration of the occupancy probability (the ECE's bins) at test end
    - class_path: callbacks.ReliabilityDiagram
    # the data set's class table, once
    - class_path: callbacks.ClassStatistics
model:
  backbone:
    name: predrnnpp
    num_hidden: [16, 16]
    filter_size: 3
    patch_size: 4
  heads:
    - name: occupancy
      channels: [occupancy]
      activation: identity
      loss: l1
  sampling:
    mode: linear
    start: 1.0
    end: 0.0
    decay_steps: 400
  lr: 0.001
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
    train: 300
    val: 40
    test: 100
    test_long: 100
    seed: 0
