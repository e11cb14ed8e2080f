# Head layout linear: one dense layer per head, 1024 -> 1 (the paper's choice, ~2050 parameters); hidden sizes scale with the hypervector size.
layout: linear
hidden: []
scale_hidden: true
l2: 0.001
max_iter: 100
solver: auto   # auto: closed-form incremental ridge for linear heads, L-BFGS with hidden layers
