# @package _global_
# Not in the paper: how pi_mix = beta * pi_expert + (1 - beta) * pi_i is realised. blend averages
# the two actions, sample picks the expert with probability beta each frame, gated lets the agent
# drive until it leaves the lane or heading gate. The default perception (NatureCNN) + avg + linear
# heads, beta0 = 0.7,
# over 5 seeds with 6 evaluation episodes per iteration: `imitcli sweep +experiment=mixing_modes`.
defaults:
  - override /pooling: avg
  - override /head: linear

run_name: mixing_modes
dagger:
  eval_episodes: 6  # >= 6 paired (seed, episode) units per seed: see `imitcli report --power`
  beta0: 0.7

hydra:
  sweeper:
    params:
      dagger.mixing: blend,sample,gated
      seed: 0,1,2,3,4
