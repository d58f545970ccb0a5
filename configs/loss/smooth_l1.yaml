# Huber_delta / delta per cell (torch smooth_l1 with beta = delta), delta = 1 (paper, appendix D, Eq. 6)
name: smooth_l1
delta: 1.0
