# Debiased Sinkhorn divergence, p = 2, blur 1 (unit-square coordinates: about the whole 128x128
# grid) (thesis appendix B.1.2, Table B.2)
name: sinkhorn
blur: 1.0
scaling: 0.5
