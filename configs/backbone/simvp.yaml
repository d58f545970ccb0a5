# SimVP with the gSTA translator at the benchmark library's Moving MNIST size (OpenSTL
# SimVP_gSTA): no patches, hid_S 64, hid_T 512, N_S 4, N_T 8, MLP ratio 8 (46.8 M parameters for
# 10 frames; the translator's width is context x hid_S, so 5 frames give fewer). Maps 5 frames to 5;
# 5 -> 15 feeds predictions back in chunks (docs/backbones.md).
model:
  backbone:
    class_path: ogm_lightning.models.SimVP
    init_args:
      patch_size: 1
      hid_s: 64
      hid_t: 512
      n_s: 4
      n_t: 8
      mlp_ratio: 8.0
      spatio_kernel: 3
