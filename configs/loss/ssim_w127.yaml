# SSIM loss, 127x127 window (thesis appendix B.1.1, Table B.1);
# form half = kornia's (1 - SSIM) / 2, as configs/loss/ssim.yaml (the 9x9 window)
name: ssim
window_size: 127
form: half
