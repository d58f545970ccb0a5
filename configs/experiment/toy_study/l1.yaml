# Toy study (thesis §4.1.4, Table 4.1): the synthetic parked-car world, L1; 16 batches of 16 per epoch.
# python -m ogm_lightning fit --config experiment/study_gpu --config experiment/toy_study/l1
# Only what differs from default.yaml (+ study_gpu): W&B group/name/tags, the head preset's loss.
trainer:
  limit_train_batches: 16
  logger:
    init_args:
      group: toy-study
      name: l1
      tags: [toy-study, l1]
model:
  heads:
    preset: occupancy  # configs/heads/occupancy.yaml
    loss: loss/l1  # configs/loss/l1.yaml
data:
  synthetic:
    world: toy
