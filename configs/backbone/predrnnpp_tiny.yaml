# PredRNNpp at the smallest size the tests train (seconds on a CPU): one layer of 4, 3x3, patch 8.
model:
  backbone:
    class_path: ogm_lightning.models.PredRNNpp
    init_args:
      num_hidden: [4]
      filter_size: 3
      patch_size: 8
