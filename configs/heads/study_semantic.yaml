# The study's multi-task variant (thesis §3.3, Table 4.3): one 1x1 convolution emitting the
# occupancy and the six semantic channels, the same loss on all seven channels, no priors in the input.
model:
  heads:
    - name: evidential_semantic
      channels: [occupancy, free, vehicle, pedestrian, cyclist, static, unknown]
      activation: identity
      loss: l1
