# NatureCNN (Mnih et al. 2015) with BatchNorm and a 4x4 convolution over the whole map: a 512-channel
# hypervector that keeps where things are; every layer trains in pretraining (perception/nature_cnn).
name: nature_cnn
weights: random
init: default            # PyTorch's init: every layer is trained in pretraining
download: false
input_size: 96
mean: [0.5, 0.5, 0.5]
std: [0.5, 0.5, 0.5]
normalisation: per_frame # each frame by its own channel mean and std (measured: carries over better than fixed)
