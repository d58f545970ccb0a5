# SSIM loss, 9x9 window (study, section 4.2; appendix B.1.1 searched 7...15 and 127);
# form half = kornia's (1 - SSIM) / 2
name: ssim
window_size: 9
form: half
