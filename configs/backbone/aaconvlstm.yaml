# Temporal-attention-augmented ConvLSTM (Lange, Itkina & Kochenderfer, 2021) with the attention of
# the authors' public configs: horizon 4, 4 heads, keys and values a quarter of each layer's width,
# 3x3 filters; stacked as 4 layers of 64 (the study's PredRNN++ width) on patch 4, so the attention
# runs on a 32x32 grid for 128x128 frames (relative positions exact up to 31 cells).
model:
  backbone:
    class_path: ogm_lightning.models.AAConvLSTM
    init_args:
      num_hidden: [64, 64, 64, 64]
      filter_size: 3
      patch_size: 4
      attention_horizon: 4
      attention_heads: 4
      attention_key: 0.25
      attention_value: 0.25
      attention_max_distance: 31
