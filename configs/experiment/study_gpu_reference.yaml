# The PredRNN++ reference implementation's widths on the study's GPU preset: Causal LSTM layers of
# 128, 64, 64, 64 with layer norm (the reference default). An overlay: give it after
# experiment/study_gpu, which holds everything else (epochs, batches, scheduled sampling):
#
#   python -m ogm_lightning fit --config experiment/study_gpu --config experiment/study_gpu_reference --config experiment/loss_study/l1
model:
  output: direct  # the study's PredRNN++ predicts frames, not a change of the last one
  lr: 0.001
  backbone:
    init_args:
      num_hidden: [128, 64, 64, 64]
      layer_norm: true
