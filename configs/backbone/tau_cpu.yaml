# TAU sized for a CPU: patch 4, hid_S 16, hid_T 64, N_S 4, N_T 4, MLP ratio 4, divergence 0.1.
model:
  backbone:
    class_path: ogm_lightning.models.TAU
    init_args:
      patch_size: 4
      hid_s: 16
      hid_t: 64
      n_s: 4
      n_t: 4
      mlp_ratio: 4.0
      divergence_alpha: 0.1
