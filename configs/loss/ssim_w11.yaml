# SSIM loss, 11x11 window (thesis appendix B.1.1, Table B.1; thesis Table 4.1 and paper Table I);
# form half = kornia's (1 - SSIM) / 2, as configs/loss/ssim.yaml (the 9x9 window)
name: ssim
window_size: 11
form: half
