# PredRNN-V2 sized for a CPU: 2 ST-LSTM layers of 16, 3x3, patch 4, decoupling weight 0.1,
# reverse scheduled sampling over default.yaml's 400-step decay.
model:
  backbone:
    class_path: ogm_lightning.models.PredRNNv2
    init_args:
      num_hidden: [16, 16]
      filter_size: 3
      patch_size: 4
      decouple_beta: 0.1
  sampling:
    mode: reverse
    end: 0.0
    decay_steps: 400
    reverse_alpha: 100
