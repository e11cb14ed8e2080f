# VGG19 convolutional part (torchvision): 512-channel hypervector, 20,024,384 parameters.
name: vgg19
weights: random
init: delta_orthogonal   # the random draw: delta_orthogonal (signal-preserving) | default (PyTorch)
download: true
input_size: 96
mean: [0.485, 0.456, 0.406]
std: [0.229, 0.224, 0.225]
normalisation: fixed   # fixed (mean/std above) | per_frame (each frame by its own channel mean/std)
