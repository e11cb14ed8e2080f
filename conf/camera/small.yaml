# A tiny camera for smoke runs and tests.
defaults:
  - default
  - _self_
width: 32
height: 32
