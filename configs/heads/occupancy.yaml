# Occupancy only: the single-task network of the loss study (one 1x1 output convolution).
model:
  heads:
    - name: occupancy
      channels: [occupancy]
      activation: identity
      loss: l1
