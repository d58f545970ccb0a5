# Stacked ConvLSTM (Shi et al., 2015) at the benchmark library's size (OpenSTL ConvLSTM-S,
# Moving MNIST): 4 layers of 128, 5x5 filters, patch 4 (11.7 M parameters).
model:
  backbone:
    class_path: ogm_lightning.models.ConvLSTM
    init_args:
      num_hidden: [128, 128, 128, 128]
      filter_size: 5
      patch_size: 4
