# Sinkhorn + L1, blur 0.01 (unit-square coordinates: about 1.3 cells on 128x128), L1 weight 1
# (thesis Table 4.1, the toy world; appendix B.1.2, Table B.2)
name: sinkhorn_l1
blur: 0.01
scaling: 0.5
l1_weight: 1.0
