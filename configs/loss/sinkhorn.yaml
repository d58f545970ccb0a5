# Debiased Sinkhorn divergence, p = 2, blur 0.01 (about 1.3 cells on a 128x128 grid) (study, section 4.2)
name: sinkhorn
blur: 0.01
scaling: 0.5
