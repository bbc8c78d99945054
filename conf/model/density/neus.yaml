# Unbiased NeuS: the opacity of each interval from the logistic CDF Phi_s(d) = sigmoid(s*d) at
# its ends (sdfrecon/models/density.py, NeuSDensity), composited in log space.
defaults:
  - base_neus   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: neus
s: 20.0                # inverse world units; learnt as s = exp(10 v) when learn_s
learn_s: true
max_slope: 1000.0      # |dSDF/dt| estimated along the ray is clamped to this
