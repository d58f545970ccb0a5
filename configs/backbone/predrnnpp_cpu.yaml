# PredRNN++ sized for a CPU, the default network (applied after configs/default.yaml): 2 layers
# of 16, 3x3 filters, patch 4.
model:
  backbone:
    class_path: ogm_lightning.models.PredRNNpp
    init_args:
      num_hidden: [16, 16]
      filter_size: 3
      patch_size: 4
