# Every visual callback with its defaults: the default callbacks list, applied after default.yaml
# by every Lightning subcommand (its one home). A list given in a later config replaces it whole;
# --config trainer/callbacks puts it back after such a config. The rich progress bar is added by the
# CLI unless --trainer.enable_progress_bar=false; the task logs the learning rate itself.
# Files land in <run_dir>/media/... and <run_dir>/tables/...; a W&B or TensorBoard logger also
# receives them. Rendering: ogm_lightning/viz/.
trainer:
  callbacks:
    # inputs, then GT and prediction for future steps 1, 3, 6, ... (and the last), every epoch;
    # GT objects outlined on the prediction: green kept, red lost (the object-recall rule)
    - class_path: ogm_lightning.callbacks.PredictionGrid
      init_args:
        every_n_epochs: 1
        num_sequences: 4
        split: val
        seed: 0
        channel: occupancy
        every: 3
        objects: true
    # the same layout as one RGB semantic map; `skip` keeps this list usable for occupancy-only
    # heads (set on_missing: error to insist on semantic heads)
    - class_path: ogm_lightning.callbacks.SemanticMaps
      init_args:
        every_n_epochs: 1
        num_sequences: 4
        split: val
        seed: 0
        mode: argmax
        on_missing: skip
    # GIF of GT beside prediction over context + test_horizon frames of the long test split
    - class_path: ogm_lightning.callbacks.RolloutVideo
      init_args:
        num_sequences: 2
        seed: 0
        channel: occupancy
        fps: 2.0
        at_fit_end: true
        at_test_end: true
    # metric vs prediction step per channel: quick evaluation at fit end, full test metrics at test end
    - class_path: ogm_lightning.callbacks.HorizonCurves
      init_args:
        at_fit_end: true
        at_test_end: true
        max_sequences: 32  # fit-end evaluation: at most this many long-test sequences
        seed: 0
    # calibration of the occupancy probability (the ECE's bins) at test end
    - class_path: ogm_lightning.callbacks.ReliabilityDiagram
    # the data set's class table, once
    - class_path: ogm_lightning.callbacks.ClassStatistics
