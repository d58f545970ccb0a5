# PredRNN++ at the benchmark library's size (OpenSTL, Moving MNIST): 4 Causal LSTM layers of 128,
# 5x5 filters, patch 4 (35.3 M parameters at 64x64). The study's own size is
# experiment/study_gpu (4 x 64). Usage: fit --config backbone/predrnnpp
model:
  backbone:
    class_path: ogm_lightning.models.PredRNNpp
    init_args:
      num_hidden: [128, 128, 128, 128]
      filter_size: 5
      patch_size: 4
