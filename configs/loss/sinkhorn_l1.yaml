# Sinkhorn + L1, blur 1 (about the whole 128x128 grid), L1 weight 1 (study, sections 4.2 and 4.3)
name: sinkhorn_l1
blur: 1.0
scaling: 0.5
l1_weight: 1.0
