# The study's GPU preset (thesis §4.1.4 / §4.2; paper §IV): PredRNN++ with 4 Causal LSTM layers,
# 5×5 filters, GHU between layers 1 and 2, batch 16, 32 batches per epoch, 200 epochs,
# Adam lr 1e-3 with exponential decay 0.977 per epoch, 5 → 5 training, tested 5 → 5 and 5 → 15.
#
# Widths. How we read "4 blocks of causal ConvLSTMs with 12 layers each": the four blocks are the
# four stacked Causal LSTM layers. A Causal LSTM has no sub-layers that count to 12 (it has 7
# convolutions), so this preset uses 64,64,64,64 without layer norm, a CPU/GPU-friendly choice of
# ours, NOT the reference default: the PredRNN++ reference implementation uses 128,64,64,64 with
# layer norm, offered as the overlay experiment/study_gpu_reference (give it after this file). For
# the other reading (12 feature channels per layer) set model.backbone.init_args.num_hidden
# [12,12,12,12].
#
# Epochs. 32 batches of 16 = 512 windows per epoch, drawn uniformly WITH REPLACEMENT from the
# train split (data.train_samples, a RandomSampler(replacement=True)): the built-in synthetic
# worlds have 300 training windows (the study's Waymo set had 10000), which would otherwise end an
# epoch after 19 batches. limit_train_batches 32 states the same length for Lightning.
#
# Scheduled sampling. The study does not mention it; the PredRNN++ reference decays the
# ground-truth probability linearly. Here it falls linearly from 1 to 0 over the first 4800 of the
# 6400 optimiser steps (200 × 32): the last quarter of training is closed-loop, as testing is.
# (experiment/toy_study/* set 2400 of 3200 for the toy table's 16-batch epochs.)
#
# Test splits. T = 5 is scored on the 10-frame test split and T = 15 on the 20-frame test_long
# split, as the study does (data.short_test_split: test; without it both come from test_long).
#
# Usage: python -m ogm_lightning fit --config experiment/study_gpu
#        (add --trainer.devices N --trainer.strategy ddp for several GPUs)
# Only what differs from default.yaml (precision stated for the record: Lightning's default).
trainer:
  max_epochs: 200
  limit_train_batches: 32
  precision: 32-true
  logger:
    init_args:
      group: study
model:
  output: direct  # the study's PredRNN++ predicts frames, not a change of the last one
  lr: 0.001
  backbone:  # init_args of the default class, PredRNN++ (backbone/predrnnpp_cpu)
    init_args:
      num_hidden: [64, 64, 64, 64]
      filter_size: 5
  sampling:
    mode: linear
    start: 1.0
    end: 0.0
    decay_steps: 4800
data:
  batch_size: 16
  num_workers: 4
  train_samples: 512
  short_test_split: test
