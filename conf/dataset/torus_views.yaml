# The synthetic torus as the views sweep (conf/sweep/views.yaml) measures novel views: rendered
# anti-aliased (3×3 rays a pixel, soft masks), so a held-out view's PSNR scores the fit and not the
# tracer's stair-stepped silhouettes (one ray a pixel: 90-97% of an all-view fit's squared error
# lay in the 8% of pixels on the silhouette), and 10 views held out of 60, so one view the 20
# training views cover poorly does not decide a seed's mean.
#   python -m sdfrecon task=fit_images dataset=torus_views dataset.n_views=20
defaults:
  - synthetic
  - _self_

camera:
  n_views: 60
supersample: 3
eval_views: 10
