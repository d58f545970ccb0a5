# Separate heads (the study's future work: more capacity per task): an occupancy head and a
# semantic head, each a small convolutional stack; softmax over the six classes.
model:
  heads:
    - name: occupancy
      channels: [occupancy]
      activation: identity
      layers: 2
      hidden: 32
      loss: l1
      weight: 1.0
    - name: semantic
      channels: [free, vehicle, pedestrian, cyclist, static, unknown]
      activation: softmax
      layers: 2
      hidden: 32
      loss: l1
      weight: 0.5
