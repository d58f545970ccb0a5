# lightning.pytorch==2.6.6
seed_everything: 2
trainer:
  accelerator: auto
  strategy: auto
  devices: 1
  num_nodes: 1
  precision: null
  logger:
    class_path: lightning.pytorch.loggers.WandbLogger
    init_args:
      name: N_seed2
      save_dir: runs/default-seed2
      version: null
      offline: true
      dir: null
      id: null
      anonymous: null
      project: ogm_lightning
      log_model: false
      experiment: null
      prefix: ''
      checkpoint_name: null
      add_file_policy: mutable
      entity: null
      notes: null
      tags: null
      config: null
      config_exclude_keys: null
      config_include_keys: null
      allow_val_change: null
      group: default
      job_type: null
      mode: null
      force: null
      reinit: null
      resume: null
      resume_from: null
      fork_from: null
      save_code: null
      tensorboard: null
      sync_tensorboard: null
      monitor_gym: null
      settings: null
  callbacks:
  - class_path: ogm_lightning.callbacks.PredictionGrid
    init_args:
      every_n_epochs: 1
      num_sequences: 4
      split: val
      seed: 0
      channel: occupancy
      every: 3
      steps: null
      scale: null
      ego: auto
      labels: true
      at_test_end: false
      batch_size: null
      objects: true
  - class_path: ogm_lightning.callbacks.SemanticMaps
    init_args:
      every_n_epochs: 1
      num_sequences: 4
      split: val
      seed: 0
      mode: argmax
      every: 3
      steps: null
      scale: null
      ego: auto
      labels: true
      at_test_end: false
      batch_size: null
      on_missing: skip
  - class_path: ogm_lightning.callbacks.RolloutVideo
    init_args:
      num_sequences: 2
      split: null
      seed: 0
      channel: occupancy
      mode: argmax
      fps: 2.0
      at_fit_end: true
      at_test_end: true
      scale: null
      ego: auto
      labels: true
      batch_size: null
  - class_path: ogm_lightning.callbacks.HorizonCurves
    init_args:
      at_fit_end: true
      at_test_end: true
      split: null
      max_sequences: 32
      seed: 0
      metrics: null
      baseline: true
      batch_size: null
  - class_path: ogm_lightning.callbacks.ReliabilityDiagram
    init_args:
      horizon: null
      channel: occupancy
  - class_path: ogm_lightning.callbacks.ClassStatistics
    init_args:
      key: data/class_statistics
  fast_dev_run: false
  max_epochs: 6
  min_epochs: null
  max_steps: -1
  min_steps: null
  max_time: null
  limit_train_batches: null
  limit_val_batches: null
  limit_test_batches: null
  limit_predict_batches: null
  overfit_batches: 0.0
  val_check_interval: null
  check_val_every_n_epoch: 1
  num_sanity_val_steps: null
  log_every_n_steps: 10
  enable_checkpointing: null
  enable_progress_bar: null
  enable_model_summary: null
  accumulate_grad_batches: 1
  gradient_clip_val: 1.0
  gradient_clip_algorithm: null
  deterministic: null
  benchmark: null
  inference_mode: true
  use_distributed_sampler: true
  profiler: null
  detect_anomaly: false
  barebones: false
  plugins: null
  sync_batchnorm: false
  reload_dataloaders_every_n_epochs: 0
  default_root_dir: runs/default-seed2
  enable_autolog_hparams: true
  model_registry: null
model:
  backbone:
    class_path: ogm_lightning.PredRNNpp
    init_args:
      num_hidden:
      - 16
      - 16
      filter_size: 3
      patch_size: 4
      layer_norm: false
      compile: false
  heads:
  - name: occupancy
    channels:
    - occupancy
    activation: identity
    loss: l2
    weight: 1.0
    layers: 1
    hidden: 64
    class_balance: 0.9999999
    change_weight: null
  loss_frames: all
  sampling:
    mode: linear
    start: 0.0
    end: 0.0
    decay_steps: 400
    reverse_alpha: 500.0
  lr: 0.0003
  lr_decay: 0.977
  weight_decay: 0.0
  test_horizons: null
  test_baseline: true
  ap_thresholds: 100
  metrics: null
  on_nonfinite: stop
  clamp_predictions: true
  output: warp
  output_bound: gated
  output_resample: nearest
  future_poses: false
  object_flow: false
  flow_loss: null
  divergence_factor: 20.0
  output_band: 10000.0
data:
  root: null
  context: 5
  horizon: 5
  test_horizon: 15
  batch_size: 8
  num_workers: 0
  input_channels:
  - occupancy
  test_split: test_long
  short_test_split: null
  predict_split: test_long
  synthetic:
    world: evidential
    train: 300
    val: 40
    test: 100
    test_long: 100
    window: 10
    long_window: 20
    recording_frames: null
    num_sequences: null
    frame_interval: null
    grid_size: 128
    cell_size: 0.3333333333333333
    seed: 0
    world_params: {}
    flow: true
  cache_dir: null
  validate: full
  generation_workers: null
  eval_channels: null
  train_samples: null
  arrays: null
run_dir: runs/default-seed2
checkpoint:
  dirpath: runs/default-seed2/checkpoints
  filename: best-{epoch:03d}
  monitor: val/loss
  verbose: false
  save_last: false
  save_top_k: 1
  save_on_exception: false
  save_weights_only: false
  mode: min
  auto_insert_metric_name: true
  every_n_train_steps: null
  train_time_interval: null
  every_n_epochs: null
  save_on_train_epoch_end: null
  enable_version_counter: true
last_checkpoint:
  dirpath: runs/default-seed2/checkpoints
  filename: last
  monitor: null
  verbose: false
  save_last: false
  save_top_k: 1
  save_on_exception: false
  save_weights_only: false
  mode: min
  auto_insert_metric_name: true
  every_n_train_steps: null
  train_time_interval: null
  every_n_epochs: null
  save_on_train_epoch_end: null
  enable_version_counter: true
ckpt_path: null
weights_only: null
