# Sinkhorn + L1, blur 0.1 (unit-square coordinates: about 13 cells on 128x128), L1 weight 1
# (thesis appendix B.1.2, Table B.2)
name: sinkhorn_l1
blur: 0.1
scaling: 0.5
l1_weight: 1.0
