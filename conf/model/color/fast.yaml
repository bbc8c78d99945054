# The project's colour network (make bench-volsdf): a small MLP on the SDF network's features,
# the point and the embedded view direction (IDR/VolSDF's rendering network, smaller).
defaults:
  - base_color   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: fast
n_frequencies: 0       # the point itself (3); the SDF features carry the detail
hidden: 64
n_layers: 2
n_features: 32         # the SDF network grows a 32-wide feature head for this
use_normals: false
use_view_dirs: true
view_frequencies: 4
view_encoding: harmonic  # harmonic: the embedded direction is an MLP input; sh: per-point spherical-harmonic
                         # coefficients up to sh_degree (a low-order view dependence that cannot paint geometry)
sh_degree: 2
view_init: random        # harmonic: the first layer's weights on the direction start random (PyTorch) or zero
plane_resolution: 512  # a triplane of 4-channel 512² feature planes for the colour detail the 128³ SDF
                       # grid cannot hold (0: none; sdfrecon/models/color_net.py). Issue 32, lego 128² at
                       # 600 s, AMD EPYC: 30.43 dB in 2,961 steps against 29.94 in 3,585 without; +17 ms a step
plane_channels: 4
plane_init_std: 0.01
