# InceptionV3 without its classifier (torchvision): 2048-channel hypervector. Needs input_size >= 75.
# Google's [-1, 1] input scaling, which is what torchvision's transform_input reproduces.
name: inceptionv3
weights: random
init: delta_orthogonal   # the random draw: delta_orthogonal (signal-preserving) | default (PyTorch)
download: true
input_size: 96
mean: [0.5, 0.5, 0.5]
std: [0.5, 0.5, 0.5]
normalisation: fixed   # fixed (mean/std above) | per_frame (each frame by its own channel mean/std)
