# MobileNet v1, width 1.0 (written in imitcli): 1024-channel hypervector, 3,206,976 parameters.
# Keras' [-1, 1] input scaling; weights: random | imagenet | path/to/checkpoint.pt
name: mobilenet
weights: random
init: delta_orthogonal   # the random draw: delta_orthogonal (signal-preserving) | default (PyTorch)
download: true
input_size: 96
mean: [0.5, 0.5, 0.5]
std: [0.5, 0.5, 0.5]
normalisation: fixed   # fixed (mean/std above) | per_frame (each frame by its own channel mean/std)
