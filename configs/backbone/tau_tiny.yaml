# TAU at the smallest size the tests train (seconds on a CPU): patch 8, hid_S 4, hid_T 8, N_S 2, N_T 2.
model:
  backbone:
    class_path: ogm_lightning.models.TAU
    init_args:
      patch_size: 8
      hid_s: 4
      hid_t: 8
      n_s: 2
      n_t: 2
