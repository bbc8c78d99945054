# The brute-force reference: every ray for every iteration, every primitive at every point.
defaults:
  - sphere_tracer
  - _self_
name: brute_force
compaction: false
culling: false
