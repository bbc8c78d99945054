# A scene of 158 primitives (12 tori, 144 spheres, 2 links), as in the reference writeup:
# two interlocking chain links at the centre, and a ring of 12 upright tori facing outwards,
# each circled by 12 spheres. Every primitive faces the camera at some point of a turntable.
defaults:
  - base_scene   # the schema (sdfrecon/config/schemas.py): types and keys checked
  - _self_

name: complex
bounds: null
objects:
  - type: link               # vertical link in the xz-plane
    center: [0.0, 0.0, 0.45]
    rotation: [90.0, 0.0, 0.0]
    half_length: 0.3
    R: 0.3
    r: 0.08
    color: [0.9, 0.75, 0.25]
  - type: link               # its partner in the yz-plane, threaded through it
    center: [0.0, 0.0, -0.45]
    rotation: [90.0, 0.0, 90.0]
    half_length: 0.3
    R: 0.3
    r: 0.08
    color: [0.75, 0.75, 0.8]
  - ring: {count: 12, radius: 2.2, axis: z, phase_deg: 0.0, hue_step: 0.0833333}
    item:
      group:
        - type: torus        # ring in the local yz-plane: its axis points away from the centre
          rotation: [0.0, 90.0, 0.0]
          R: 0.3
          r: 0.07
          color: [0.9, 0.3, 0.3]
        - ring: {count: 12, radius: 0.45, axis: x, phase_deg: 15.0, hue_step: 0.0833333}
          item:
            type: sphere
            radius: 0.06
            color: [0.3, 0.6, 0.95]
view:
  width: 256
  height: 256
  fov_deg: 50.0
  radius: 6.0
  elevation_deg: 25.0
  up: z
  target: [0.0, 0.0, 0.0]
  n_views: 36
