# Head layout 1024-512: 1024 -> 512 -> 1 per head; hidden sizes scale with the hypervector size.
layout: 1024-512
hidden: [512]
scale_hidden: true
l2: 0.001
max_iter: 100
solver: lbfgs  # lbfgs: cross-entropy by L-BFGS | ridge: closed-form incremental, linear heads only
memory: 0        # the k hypervectors before the frame that the heads also see (imitcli.memory); 0: the paper's
memory_stride: 1  # frames between the memory's hypervectors: h(t-s), h(t-2s), ...; 1: the k frames just before
slow_weight: 1.0  # weight of the frames whose throttle label slows or stops in the throttle loss; 1: the paper's plain loss
