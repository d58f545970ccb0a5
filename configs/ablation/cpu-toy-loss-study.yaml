# Thesis Table 4.1 on CPU: the toy world (one crossing pedestrian among parked cars), occupancy
# only, trained with L1, SSIM (11x11 window), Sinkhorn (blur 0.01) and Sinkhorn + L1 (blur 0.01).
#
#   python -m ogm_lightning ablate configs/ablation/cpu-toy-loss-study.yaml          # run + table
#   python -m ogm_lightning ablate configs/ablation/cpu-toy-loss-study.yaml --print_only true  # commands only
#
# CPU-sized, not the study's GPU preset: the default model of configs/default.yaml (PredRNN++,
# 2 layers of 16, 3x3 filters, patch 4), batch 8, 16 batches per epoch (the study's toy epochs
# are 16 batches, of 16), 20 epochs = 320 optimiser steps; the study's 200 epochs are
# `--config configs/experiment/study_gpu.yaml` on a GPU.
# Wall times of the committed run are in docs/results/cpu_studies.md.
# Every run is tested 5 -> 5 and 5 -> 15 on its last.ckpt; the table reports mean ± std over
# test sequences and the change against L1 in per cent.
out: runs/ablation/cpu-toy-loss-study
baseline: l1
args:
  trainer.logger.init_args.group: cpu-toy-loss-study  # W&B: apart from the GPU study's runs
  model.output: direct  # the study's output and lr (the warp rows below set their own)
  model.lr: 0.001
  data.synthetic.world: toy
  data.batch_size: 8
  # a plain shuffle of the train split per epoch (the experiment files draw 256 windows with
  # replacement, the study's 16 batches of 16)
  data.train_samples: null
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
runs:  # the rows of configs/experiment/toy_study (heads, losses, the toy world) ...
  - name: l1
    configs: [experiment/toy_study/l1]
  - name: ssim
    configs: [experiment/toy_study/ssim]
  - name: sinkhorn
    configs: [experiment/toy_study/sinkhorn]
  - name: sinkhorn_l1
    configs: [experiment/toy_study/sinkhorn_l1]
  # ... and the same heads and losses in the warp output (configs/default.yaml's, but with the
  # learned object flow that the default has dropped, docs/results/default_warp.md): the last observed frame moved once per horizon by the ego motion from the data
  # set's poses plus a learned object flow, resampled nearest, plus a zero-initialised correction
  # (untrained it is the ego-motion baseline; the toy world's poses are all zero, so that baseline
  # is Persistence there), trained closed loop (sampling start and end 0) at lr 3e-4. Sinkhorn
  # alone is left out of the warp rows: the question asked of them is whether SSIM and
  # Sinkhorn + L1 keep more objects than L1, and a Sinkhorn run costs four L1 runs.
  - name: warp_l1
    configs: [experiment/toy_study/l1]
    args: {model.output: warp, model.object_flow: true, model.output_resample: nearest, model.lr: 0.0003,
           model.sampling.start: 0.0, model.sampling.end: 0.0, trainer.logger.init_args.name: warp_l1}
  - name: warp_ssim
    configs: [experiment/toy_study/ssim]
    args: {model.output: warp, model.object_flow: true, model.output_resample: nearest, model.lr: 0.0003,
           model.sampling.start: 0.0, model.sampling.end: 0.0, trainer.logger.init_args.name: warp_ssim}
  - name: warp_sinkhorn_l1
    configs: [experiment/toy_study/sinkhorn_l1]
    args: {model.output: warp, model.object_flow: true, model.output_resample: nearest, model.lr: 0.0003,
           model.sampling.start: 0.0, model.sampling.end: 0.0, trainer.logger.init_args.name: warp_sinkhorn_l1}
