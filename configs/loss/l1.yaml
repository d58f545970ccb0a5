# L1 loss: mean absolute error per cell (the study's per-pixel baseline, section 4.2)
name: l1
