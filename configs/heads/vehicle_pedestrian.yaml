# Occupancy plus two semantic classes, each a sigmoid channel trained with binary cross-entropy.
model:
  heads:
    - name: occupancy
      channels: [occupancy]
      activation: identity
      loss: l1
    - name: road_users
      channels: [vehicle, pedestrian]
      activation: sigmoid
      layers: 2
      hidden: 32
      loss: bce
      weight: 0.5
