# Debiased Sinkhorn divergence, p = 2, blur 0.0001 (unit-square coordinates: 0.013 cells on a
# 128x128 grid, close to exact transport) (thesis appendix B.1.2, Table B.2)
name: sinkhorn
blur: 1.0e-4
scaling: 0.5
