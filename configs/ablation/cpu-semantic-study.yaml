# Head ablation on the evidential world (thesis §4.3 and its future work), all heads trained with
# L1: occupancy only; + all six semantic classes from one 7-channel 1x1 convolution (the study's
# multi-task network); separate occupancy and semantic heads; separate heads + class balance.
#
#   python -m ogm_lightning ablate configs/ablation/cpu-semantic-study.yaml          # run + table
#   python -m ogm_lightning ablate configs/ablation/cpu-semantic-study.yaml --print_only true  # commands only
#
# CPU-sized: the default model of configs/default.yaml, batch 8, 16 batches per epoch, 20 epochs
# (wall times of the committed run: docs/results/cpu_studies.md). The table compares every head
# on the channels it predicts; the occupancy rows compare all of them (baseline: occupancy only).
out: runs/ablation/cpu-semantic-study
baseline: occupancy
args:
  trainer.logger.init_args.group: cpu-semantic-study  # W&B: apart from the GPU study's runs
  model.output: direct  # the study's output and lr (the warp rows below set their own)
  model.lr: 0.001
  data.synthetic.world: evidential
  data.batch_size: 8
  trainer.max_epochs: 20
  trainer.limit_train_batches: 16
  trainer.limit_val_batches: 5
  # the direct rows: teacher forcing decaying from 1 to 0 over the first 240 of the 20 x 16 = 320
  # steps, so the last quarter is closed loop, as testing is (default.yaml trains closed loop
  # throughout, as the warp rows do)
  model.sampling.start: 1.0
  model.sampling.end: 0.0
  model.sampling.decay_steps: 240
  # T = 5 on the 10-frame test split, T = 15 on the 20-frame test_long split, as the study
  data.short_test_split: test
runs:  # the rows of configs/experiment/head_ablation (heads, all trained with L1)
  - name: occupancy
    configs: [experiment/head_ablation/occupancy]
  - name: semantic7
    configs: [experiment/head_ablation/semantic7]
  - name: separate
    configs: [experiment/head_ablation/separate]
  - name: separate_balanced
    configs: [experiment/head_ablation/separate_balanced]
  # ... and the same heads in the warp output (configs/default.yaml's, but with the learned object
  # flow that the default has dropped, docs/results/default_warp.md):
  # occupancy and class probabilities start from the last observed frame's, moved once per
  # horizon by the ego motion from the data set's poses plus a learned object flow, resampled
  # nearest, plus a zero-initialised correction (untrained it is the ego-motion baseline),
  # trained closed loop (sampling start and end 0) at lr 3e-4
  - name: warp_occupancy
    configs: [experiment/head_ablation/occupancy]
    args: {model.output: warp, model.object_flow: true, model.output_resample: nearest, model.lr: 0.0003,
           model.sampling.start: 0.0, model.sampling.end: 0.0, trainer.logger.init_args.name: warp_occupancy}
  - name: warp_semantic7
    configs: [experiment/head_ablation/semantic7]
    args: {model.output: warp, model.object_flow: true, model.output_resample: nearest, model.lr: 0.0003,
           model.sampling.start: 0.0, model.sampling.end: 0.0, trainer.logger.init_args.name: warp_semantic7}
  - name: warp_separate
    configs: [experiment/head_ablation/separate]
    args: {model.output: warp, model.object_flow: true, model.output_resample: nearest, model.lr: 0.0003,
           model.sampling.start: 0.0, model.sampling.end: 0.0, trainer.logger.init_args.name: warp_separate}
  - name: warp_separate_balanced
    configs: [experiment/head_ablation/separate_balanced]
    args: {model.output: warp, model.object_flow: true, model.output_resample: nearest, model.lr: 0.0003,
           model.sampling.start: 0.0, model.sampling.end: 0.0, trainer.logger.init_args.name: warp_separate_balanced}
