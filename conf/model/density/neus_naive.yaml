# The reference writeup's "naive" NeuS density: sigma = s e^(-s d) / (1 + e^(-s d))^2, the
# logistic density of the SDF (biased: its weight peaks before the surface).
defaults:
  - base_neus_naive   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: neus_naive
s: 50.0
learn_s: true
