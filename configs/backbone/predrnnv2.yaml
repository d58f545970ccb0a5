# PredRNN-V2 (Wang et al., 2022) at the paper's and the benchmark library's size: 4 ST-LSTM
# layers of 128, 5x5, patch 4 (23.9 M parameters), memory-decoupling loss weight 0.1, reverse
# scheduled sampling. The library's schedule runs over 50 000 iterations; this one is fitted to
# the study's 6400 steps (experiment/study_gpu): context inputs reach ground truth with a time
# constant of 1000 steps, future inputs fall linearly from 0.5 to 0 over 4800.
model:
  backbone:
    class_path: ogm_lightning.models.PredRNNv2
    init_args:
      num_hidden: [128, 128, 128, 128]
      filter_size: 5
      patch_size: 4
      decouple_beta: 0.1
  sampling:
    mode: reverse
    end: 0.0
    decay_steps: 4800
    reverse_alpha: 1000
