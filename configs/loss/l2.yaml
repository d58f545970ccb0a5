# L2 loss: mean squared error per cell (paper, appendix D)
name: l2
