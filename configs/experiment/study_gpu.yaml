# The study's GPU preset (thesis §4.1.4 / §4.2; paper §IV): PredRNN++ with 4 Causal LSTM layers,
# 5×5 filters, GHU between layers 1 and 2, batch 16, 32 batches per epoch, 200 epochs,
# Adam lr 1e-3 with exponential decay 0.977 per epoch, 5 → 5 training, tested 5 → 5 and 5 → 15.
#
# How we read "4 blocks of causal ConvLSTMs with 12 layers each": the four blocks are the four
# stacked Causal LSTM layers of the reference implementation. A Causal LSTM has no sub-layers that
# count to 12 (it has 7 convolutions), so the widths follow the reference default 64,64,64,64.
# For the other reading (12 feature channels per layer) set model.backbone.num_hidden [12,12,12,12].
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
  backbone:
    num_hidden: [64, 64, 64, 64]
    filter_size: 5
  sampling:
    decay_steps: 5000
data:
  batch_size: 16
  num_workers: 4
