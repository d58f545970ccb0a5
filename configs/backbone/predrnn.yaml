# PredRNN (ST-LSTM, zigzag memory; Wang et al., 2017) at the paper's and the benchmark library's
# size: 4 layers of 128, 5x5 filters, patch 4 (23.8 M parameters).
model:
  backbone:
    class_path: ogm_lightning.models.PredRNN
    init_args:
      num_hidden: [128, 128, 128, 128]
      filter_size: 5
      patch_size: 4
