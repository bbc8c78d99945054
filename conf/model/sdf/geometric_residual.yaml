# The geometric MLP plus a 64³ grid of signed-distance offsets, zero at the start
# (sdfrecon/models/residual_grid.py): local capacity where the MLP is too smooth, such as a thin leg
# under a large flat seat (README, "Where a leg meets a plate"). task=fit_points' default; the fit
# lets only the offsets near the data move (task.train.residual_support).
defaults:
  - geometric
  - _self_

name: geometric_residual
residual_resolution: 64
