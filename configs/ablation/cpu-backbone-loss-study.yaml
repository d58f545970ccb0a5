# Does the effect of the loss survive a change of network? Four backbones (PredRNN++, ConvLSTM,
# SimVP, the attention-augmented ConvLSTM) at their CPU presets, each trained with L1 and with
# SSIM (11x11 window, the study's torchgeometry form) on the toy world, in the warp output mode
# at lr 3e-3 (the fed frame moved by a predicted flow plus a zero-initialised correction; the
# best setting of the output-mode search), on the schedule of cpu-toy-loss-study.yaml. The
# predrnnpp rows repeat that study's warp_l1 and warp_ssim settings; the committed results
# (docs/results/cpu-backbone-loss-study/predrnnpp_*) are copies of those runs, not trained a
# second time.
#
#   python -m ogm_lightning ablate configs/ablation/cpu-backbone-loss-study.yaml          # run + table
#   python -m ogm_lightning ablate configs/ablation/cpu-backbone-loss-study.yaml --print_only true  # commands only
#
# Every run is tested 5 -> 5 and 5 -> 15 on its last.ckpt; the table reports mean ± std over test
# sequences (with Persistence beside each run) and the change against predrnnpp_l1 in per cent.
out: runs/ablation/cpu-backbone-loss-study
baseline: predrnnpp_l1
args:
  data.synthetic.world: toy
  data.batch_size: 8
  trainer.max_epochs: 20
  trainer.limit_train_batches: 16
  trainer.limit_val_batches: 5
  model.sampling.decay_steps: 240
  model.output: warp
  model.lr: 0.003
  # the settings these runs had, pinned against later changes of configs/default.yaml: teacher
  # forcing decaying from 1 to 0
  model.sampling.start: 1.0
  model.sampling.end: 0.0
  # the warp these runs had: a learned object flow, bilinear resampling
  model.object_flow: true
  model.output_resample: bilinear
  data.train_samples: null  # a plain shuffle of the train split per epoch, as cpu-toy-loss-study
  data.short_test_split: test
runs:
  - name: predrnnpp_l1
    args:
      model.backbone: {class_path: ogm_lightning.models.PredRNNpp, init_args: {num_hidden: [16, 16], filter_size: 3, patch_size: 4}}
      model.heads: [{name: occupancy, channels: [occupancy], activation: identity, loss: {name: l1}}]
  - name: predrnnpp_ssim
    args:
      model.backbone: {class_path: ogm_lightning.models.PredRNNpp, init_args: {num_hidden: [16, 16], filter_size: 3, patch_size: 4}}
      model.heads: [{name: occupancy, channels: [occupancy], activation: identity, loss: {name: ssim, window_size: 11, padding: zeros, form: torchgeometry}}]
  - name: convlstm_l1
    args:
      model.backbone: {class_path: ogm_lightning.models.ConvLSTM, init_args: {num_hidden: [16, 16], filter_size: 3, patch_size: 4}}
      model.heads: [{name: occupancy, channels: [occupancy], activation: identity, loss: {name: l1}}]
  - name: convlstm_ssim
    args:
      model.backbone: {class_path: ogm_lightning.models.ConvLSTM, init_args: {num_hidden: [16, 16], filter_size: 3, patch_size: 4}}
      model.heads: [{name: occupancy, channels: [occupancy], activation: identity, loss: {name: ssim, window_size: 11, padding: zeros, form: torchgeometry}}]
  - name: simvp_l1
    args:
      model.backbone: {class_path: ogm_lightning.models.SimVP, init_args: {patch_size: 4, hid_s: 16, hid_t: 64, n_s: 4, n_t: 4, mlp_ratio: 4.0}}
      model.heads: [{name: occupancy, channels: [occupancy], activation: identity, loss: {name: l1}}]
  - name: simvp_ssim
    args:
      model.backbone: {class_path: ogm_lightning.models.SimVP, init_args: {patch_size: 4, hid_s: 16, hid_t: 64, n_s: 4, n_t: 4, mlp_ratio: 4.0}}
      model.heads: [{name: occupancy, channels: [occupancy], activation: identity, loss: {name: ssim, window_size: 11, padding: zeros, form: torchgeometry}}]
  - name: aaconvlstm_l1
    args:
      model.backbone: {class_path: ogm_lightning.models.AAConvLSTM, init_args: {num_hidden: [16, 16], filter_size: 3, patch_size: 8, attention_horizon: 2, attention_heads: 1, attention_max_distance: 15}}
      model.heads: [{name: occupancy, channels: [occupancy], activation: identity, loss: {name: l1}}]
  - name: aaconvlstm_ssim
    args:
      model.backbone: {class_path: ogm_lightning.models.AAConvLSTM, init_args: {num_hidden: [16, 16], filter_size: 3, patch_size: 8, attention_horizon: 2, attention_heads: 1, attention_max_distance: 15}}
      model.heads: [{name: occupancy, channels: [occupancy], activation: identity, loss: {name: ssim, window_size: 11, padding: zeros, form: torchgeometry}}]
