# Attention-augmented ConvLSTM sized for a CPU: 2 layers of 16, 3x3, patch 8 (the attention runs
# on a 16x16 grid for 128x128 frames), horizon 2, one head.
model:
  backbone:
    class_path: ogm_lightning.models.AAConvLSTM
    init_args:
      num_hidden: [16, 16]
      filter_size: 3
      patch_size: 8
      attention_horizon: 2
      attention_heads: 1
      attention_key: 0.25
      attention_value: 0.25
      attention_max_distance: 15
