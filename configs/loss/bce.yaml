# Binary cross-entropy per cell on probabilities clamped to [eps, 1 - eps] (paper, appendix D);
# set logits: true when the head emits raw scores
name: bce
logits: false
eps: 1.0e-6
