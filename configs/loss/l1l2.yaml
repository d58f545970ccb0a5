# L1 + lam * L2 per cell, lam = 1 as in the paper (appendix D, Eq. 4)
name: l1l2
lam: 1.0
