# VolSDF: sigma(x) = alpha * Psi_beta(-d(x)), Psi_beta the Laplace CDF (sdfrecon/models/density.py).
defaults:
  - base_volsdf   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: volsdf
beta: 0.05             # world units; the starting value when learnable (make bench-volsdf: 0.05 beat 0.1)
alpha: null            # null: alpha = 1/beta (VolSDF's choice); a number: fixed (or learnable) alpha
learn_beta: true
learn_alpha: false
beta_min: 1.0e-4       # a learnable beta stays above this
