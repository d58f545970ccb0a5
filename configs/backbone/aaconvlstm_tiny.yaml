# AAConvLSTM at the smallest size the tests train (seconds on a CPU): one layer of 4, 3x3, patch 8, attention horizon 2, one head.
model:
  backbone:
    class_path: ogm_lightning.models.AAConvLSTM
    init_args:
      num_hidden: [4]
      filter_size: 3
      patch_size: 8
      attention_horizon: 2
      attention_heads: 1
      attention_max_distance: 15
