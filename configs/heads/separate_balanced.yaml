# Separate heads with class-balanced weighting (Cui et al. 2019) from the train split's cell
# counts: weight_c = (1 - beta) / (1 - beta^n_c), normalised to mean 1. With cell counts in the
# millions, beta must be close to 1 for the effective numbers to differ; 0.9999 caps the effective
# number of a class near 10^4 cells, which lifts pedestrians and cyclists over free and unknown.
model:
  heads:
    - name: occupancy
      channels: [occupancy]
      activation: identity
      layers: 2
      hidden: 32
      loss: l1
      weight: 1.0
      class_balance: 0.9999
    - name: semantic
      channels: [free, vehicle, pedestrian, cyclist, static, unknown]
      activation: softmax
      layers: 2
      hidden: 32
      loss: l1
      weight: 0.5
      class_balance: 0.9999
