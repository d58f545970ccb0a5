# TAU (temporal attention unit) at the benchmark library's Moving MNIST size: no patches,
# hid_S 64, hid_T 512, N_S 4, N_T 8, MLP ratio 8 (44.7 M parameters for 10 frames), differential
# divergence regulariser weight 0.1. Maps 5 frames to 5; 5 -> 15 in chunks (docs/backbones.md).
model:
  backbone:
    class_path: ogm_lightning.models.TAU
    init_args:
      patch_size: 1
      hid_s: 64
      hid_t: 512
      n_s: 4
      n_t: 8
      mlp_ratio: 8.0
      spatio_kernel: 3
      divergence_alpha: 0.1
