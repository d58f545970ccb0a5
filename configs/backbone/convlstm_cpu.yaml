# Stacked ConvLSTM sized for a CPU: 2 layers of 16, 3x3 filters, patch 4.
model:
  backbone:
    class_path: ogm_lightning.models.ConvLSTM
    init_args:
      num_hidden: [16, 16]
      filter_size: 3
      patch_size: 4
