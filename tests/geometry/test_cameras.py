"""Cameras (sdfrecon/geometry/camera.py): poses, intrinsics, rays, the Blender/NeRF convention."""
from __future__ import annotations

import math

import pytest
import torch

from sdfrecon.config.errors import ConfigError
from sdfrecon.geometry.camera import Camera, blender_to_opencv, opencv_to_blender, ray_sphere_interval
from sdfrecon.geometry.camera_settings import cameras_from_config
from sdfrecon.geometry.poses import axis_vector, look_at, orbit_poses

I3 = torch.eye(3, dtype=torch.float64)


def _random_pose(gen: torch.Generator) -> torch.Tensor:
    """A random rigid camera-to-world matrix (float64)."""
    q, _ = torch.linalg.qr(torch.randn(3, 3, dtype=torch.float64, generator=gen))
    if torch.det(q) < 0:
        q[:, 0] = -q[:, 0]
    m = torch.eye(4, dtype=torch.float64)
    m[:3, :3], m[:3, 3] = q, torch.randn(3, dtype=torch.float64, generator=gen) * 3
    return m


# -- look_at / orbit ---------------------------------------------------------------------------
@pytest.mark.parametrize("eye,target,up", [
    ((3.0, 0.0, 1.5), (0.0, 0.0, 0.0), "z"),
    ((-1.0, 2.0, 0.5), (0.5, -0.5, 0.2), "z"),
    ((0.0, 4.0, 0.0), (0.0, 0.0, 0.0), "y"),   # looking along the up axis: degenerate case
    ((0.0, 0.0, 3.0), (0.0, 0.0, 0.0), "z"),
    ((2.0, 1.0, -1.0), (0.0, 0.0, 0.0), (0.0, 1.0, 1.0)),
])
def test_look_at_is_a_proper_rigid_pose(eye, target, up):
    """Rotation orthonormal with det +1, camera at eye, +z (OpenCV forward) toward the target."""
    c2w = look_at(eye, target, up)
    rot = c2w[:3, :3]
    assert torch.allclose(rot.T @ rot, I3, atol=1e-12)
    assert torch.det(rot) == pytest.approx(1.0, abs=1e-12)
    assert torch.allclose(c2w[:3, 3], torch.tensor(eye, dtype=torch.float64))
    assert torch.allclose(c2w[3], torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64))
    fwd = torch.tensor(target, dtype=torch.float64) - torch.tensor(eye, dtype=torch.float64)
    assert torch.allclose(rot[:, 2], fwd / fwd.norm(), atol=1e-12)


def test_look_at_image_up_follows_up_axis():
    """With z up, the image's 'down' (+y) points downwards in the world and right is horizontal."""
    c2w = look_at((3.0, 0.0, 1.5), (0.0, 0.0, 0.0), "z")
    right, down = c2w[:3, 0], c2w[:3, 1]
    assert float(down[2]) < 0
    assert float(right[2]) == pytest.approx(0.0, abs=1e-12)
    # camera on +x looking at the origin: +y of the world appears to the right
    assert torch.allclose(right, torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64), atol=1e-12)


def test_look_at_rejects_coincident_eye_and_target():
    """eye == target has no viewing direction."""
    with pytest.raises(ConfigError):
        look_at((1.0, 1.0, 1.0), (1.0, 1.0, 1.0))


@pytest.mark.parametrize("up", ["z", "y", "x", "-z"])
def test_orbit_poses_ring_geometry(up):
    """n poses at distance radius from the target, at the given elevation toward `up`, evenly spread."""
    n, radius, elev = 7, 2.5, 20.0
    target = torch.tensor([0.1, -0.2, 0.3], dtype=torch.float64)
    poses = orbit_poses(n, radius, elev, up, target.tolist(), start_azimuth_deg=10.0)
    assert poses.shape == (n, 4, 4) and poses.dtype == torch.float64
    up_v = axis_vector(up)
    rel = poses[:, :3, 3] - target
    assert torch.allclose(rel.norm(dim=-1), torch.full((n,), radius, dtype=torch.float64))
    sin_el = (rel @ up_v) / radius
    assert torch.allclose(sin_el, torch.full((n,), math.sin(math.radians(elev)), dtype=torch.float64))
    for p in poses:  # every camera looks at the target
        fwd = (target - p[:3, 3]) / radius
        assert torch.allclose(p[:3, 2], fwd, atol=1e-12)
    # even azimuth spacing: neighbouring horizontal components are 360/n degrees apart
    horiz = rel - (rel @ up_v)[:, None] * up_v
    horiz = horiz / horiz.norm(dim=-1, keepdim=True)
    cosines = (horiz * horiz.roll(-1, 0)).sum(-1)
    assert torch.allclose(cosines, torch.full((n,), math.cos(2 * math.pi / n), dtype=torch.float64))


def test_orbit_poses_validation():
    """n_views < 1, non-positive radius and unknown up axis are config errors naming the field."""
    with pytest.raises(ConfigError, match="camera.n_views"):
        orbit_poses(0, 3.0)
    with pytest.raises(ConfigError, match="camera.radius"):
        orbit_poses(2, 0.0)
    with pytest.raises(ConfigError, match="camera.up"):
        orbit_poses(2, 3.0, up="w")


# -- intrinsics --------------------------------------------------------------------------------
def test_from_fov_and_from_focal_agree():
    """A camera from a FOV equals the one from the equivalent focal length; camera_angle_x inverts."""
    c2w = look_at((3.0, 0.0, 0.0))
    a = Camera.from_fov(64, 48, 60.0, c2w)
    f = 0.5 * 64 / math.tan(math.radians(30.0))
    b = Camera.from_focal(64, 48, f, c2w)
    assert (a.fx, a.fy, a.cx, a.cy) == pytest.approx((b.fx, b.fy, b.cx, b.cy))
    assert (a.cx, a.cy) == (32.0, 24.0)
    assert a.camera_angle_x == pytest.approx(math.radians(60.0))
    oa, da = a.rays()
    ob, db = b.rays()
    assert torch.allclose(da, db) and torch.allclose(oa, ob)


@pytest.mark.parametrize("kwargs,field", [
    (dict(width=0), "camera.width/height"),
    (dict(fx=-1.0), "camera.fx"),
    (dict(fy=float("nan")), "camera.fy"),
    (dict(c2w=torch.eye(3)), "camera.c2w"),
])
def test_camera_validation(kwargs, field):
    """Bad intrinsics or pose shapes are ConfigErrors naming the field."""
    base = dict(width=8, height=8, fx=8.0, fy=8.0, cx=4.0, cy=4.0, c2w=torch.eye(4))
    base.update(kwargs)
    with pytest.raises(ConfigError) as exc:
        Camera(**base)
    assert exc.value.field == field


def test_fov_out_of_range():
    """A field of view must lie strictly between 0 and 180 degrees."""
    for fov in (0.0, 180.0, -5.0):
        with pytest.raises(ConfigError, match="camera.fov_deg"):
            Camera.from_fov(8, 8, fov, torch.eye(4))


# -- rays / projection -------------------------------------------------------------------------
def test_rays_unit_directions_from_the_camera_centre(small_camera):
    """rays() gives H·W rays from the camera centre with unit directions."""
    o, d = small_camera.rays()
    assert o.shape == d.shape == (48 * 48, 3)
    assert o.dtype == torch.float32
    assert torch.allclose(d.norm(dim=-1), torch.ones(48 * 48), atol=1e-6)
    assert torch.allclose(o, small_camera.center.float().expand_as(o))


def test_centre_pixel_ray_points_at_target():
    """With an odd image size the middle pixel's centre is the principal point: it sees the target."""
    eye, target = torch.tensor([3.0, 1.0, 1.5]), torch.tensor([0.2, -0.1, 0.3])
    cam = Camera.from_fov(33, 21, 50.0, look_at(eye.tolist(), target.tolist()))
    _, d = cam.rays(dtype=torch.float64)
    centre = d.reshape(21, 33, 3)[10, 16]
    want = (target - eye).double()
    assert torch.allclose(centre, want / want.norm(), atol=1e-12)


def test_rays_row_major_orientation(small_camera):
    """Index v·W + u: u grows to the camera's right, v downwards (OpenCV)."""
    _, d = small_camera.rays(dtype=torch.float64)
    img = d.reshape(48, 48, 3)
    right, down = small_camera.c2w[:3, 0], small_camera.c2w[:3, 1]
    assert float((img[24, -1] - img[24, 0]) @ right) > 0
    assert float((img[-1, 24] - img[0, 24]) @ down) > 0


def test_project_inverts_rays():
    """Points along each pixel's ray project back to that pixel's centre (u + 0.5, v + 0.5)."""
    cam = Camera(40, 30, 35.0, 37.0, 19.0, 16.0, look_at((2.0, -2.0, 1.0), (0.0, 0.0, 0.2)))
    o, d = cam.rays(dtype=torch.float64)
    t = torch.rand(len(o), dtype=torch.float64) * 4 + 0.5
    uv = cam.project(o + t[:, None] * d)
    vv, uu = torch.meshgrid(torch.arange(30.0), torch.arange(40.0), indexing="ij")
    want = torch.stack([uu.reshape(-1) + 0.5, vv.reshape(-1) + 0.5], -1).double()
    assert torch.allclose(uv, want, atol=1e-9)


# -- Blender / NeRF ----------------------------------------------------------------------------
def test_blender_opencv_round_trip():
    """The conversions are mutually inverse (and each its own inverse)."""
    gen = torch.Generator().manual_seed(1)
    m = torch.stack([_random_pose(gen) for _ in range(5)])
    assert torch.allclose(blender_to_opencv(opencv_to_blender(m)), m, atol=1e-12)
    assert torch.allclose(opencv_to_blender(blender_to_opencv(m)), m, atol=1e-12)


def test_blender_camera_looks_down_its_minus_z():
    """OpenCV +z (forward) is Blender −z; OpenCV +y (down) is Blender −y; x is shared."""
    gen = torch.Generator().manual_seed(2)
    m = _random_pose(gen)
    cv = blender_to_opencv(m)
    assert torch.allclose(cv[:3, 2], -m[:3, 2])
    assert torch.allclose(cv[:3, 1], -m[:3, 1])
    assert torch.allclose(cv[:3, 0], m[:3, 0])
    assert torch.allclose(cv[:3, 3], m[:3, 3])


def test_from_blender_nerf_frame():
    """A NeRF-synthetic frame (camera on a sphere, −z at the origin) sees the origin in its centre,
    and blender_matrix() / camera_angle_x give the inputs back."""
    eye = torch.tensor([0.0, -4.0, 2.0], dtype=torch.float64)
    back = eye / eye.norm()                         # Blender +z: away from the look direction
    right = torch.linalg.cross(torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64), back)
    right = right / right.norm()
    up = torch.linalg.cross(back, right)
    m = torch.eye(4, dtype=torch.float64)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, up, back, eye
    angle = 0.6911112070083618  # the NeRF lego scene's camera_angle_x
    cam = Camera.from_blender(m.tolist(), 41, 41, angle)
    assert torch.allclose(cam.blender_matrix(), m, atol=1e-12)
    assert cam.camera_angle_x == pytest.approx(angle, rel=1e-12)
    _, d = cam.rays(dtype=torch.float64)
    assert torch.allclose(d[20 * 41 + 20], -back, atol=1e-12)
    # image up (−v) is Blender +y
    assert float(cam.c2w[:3, 1] @ up) == pytest.approx(-1.0)


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_from_blender_rejects_non_finite_matrix(bad):
    """NaN / Inf in a transform_matrix is a ConfigError naming transform_matrix."""
    m = torch.eye(4, dtype=torch.float64)
    m[1, 3] = bad
    with pytest.raises(ConfigError, match="transform_matrix"):
        Camera.from_blender(m, 8, 8, 0.7)
    with pytest.raises(ConfigError, match="transform_matrix"):
        Camera.from_blender(torch.eye(3), 8, 8, 0.7)


def test_camera_rejects_nan_pose():
    """A NaN camera-to-world matrix given directly is refused too."""
    m = torch.eye(4)
    m[0, 0] = float("nan")
    with pytest.raises(ConfigError, match="camera.c2w"):
        Camera.from_focal(8, 8, 8.0, m)


# -- ray / sphere interval ---------------------------------------------------------------------
def test_ray_sphere_interval_cases():
    """Entry/exit distances for a hit from outside, a start inside (near = 0), a miss, and a
    sphere behind the ray's origin."""
    o = torch.tensor([[-3.0, 0.0, 0.0], [0.5, 0.0, 0.0], [-3.0, 2.0, 0.0], [3.0, 0.0, 0.0],
                      [-3.0, 0.6, 0.0]], dtype=torch.float64)
    d = torch.tensor([[1.0, 0.0, 0.0]] * 5, dtype=torch.float64)
    near, far, hit = ray_sphere_interval(o, d, torch.zeros(3), 1.0)
    assert hit.tolist() == [True, True, False, False, True]
    assert near[0] == pytest.approx(2.0) and far[0] == pytest.approx(4.0)
    assert near[1] == 0.0 and far[1] == pytest.approx(0.5)
    assert near[4] == pytest.approx(3.0 - 0.8) and far[4] == pytest.approx(3.0 + 0.8)


def test_ray_sphere_interval_contains_the_sphere_points():
    """For random rays, the entry and exit points lie on the sphere (within float error)."""
    o = torch.randn(500, 3, dtype=torch.float64) * 2
    d = torch.nn.functional.normalize(torch.randn(500, 3, dtype=torch.float64), dim=-1)
    c = torch.tensor([0.3, -0.2, 0.1], dtype=torch.float64)
    near, far, hit = ray_sphere_interval(o, d, c, 1.2)
    outside = (o - c).norm(dim=-1) > 1.2
    sel = hit & outside
    assert sel.any() and (~hit).any()
    for t in (near[sel], far[sel]):
        p = o[sel] + t[:, None] * d[sel]
        assert torch.allclose((p - c).norm(dim=-1), torch.full_like(t, 1.2), atol=1e-9)
    assert torch.all(near[hit & ~outside] == 0)


# -- from config --------------------------------------------------------------------------------
def test_cameras_from_config_orbit_and_look_at():
    """The two camera kinds; focal (when set) wins over fov_deg."""
    cams = cameras_from_config({"kind": "orbit", "n_views": 3, "radius": 4.0, "elevation_deg": 10.0,
                                "up": "z", "width": 16, "height": 12, "fov_deg": 40.0, "focal": None})
    assert len(cams) == 3 and (cams[0].width, cams[0].height) == (16, 12)
    assert cams[0].camera_angle_x == pytest.approx(math.radians(40.0))
    one = cameras_from_config({"kind": "look_at", "eye": [3.0, 0.0, 1.0], "width": 8, "height": 8,
                               "focal": 20.0})
    assert len(one) == 1 and one[0].fx == 20.0
    assert torch.allclose(one[0].center, torch.tensor([3.0, 0.0, 1.0], dtype=torch.float64))


@pytest.mark.parametrize("cfg,field", [
    ({"kind": "orbit", "width": 0, "height": 8}, "camera.width"),
    ({"kind": "orbit", "width": 8, "height": True}, "camera.height"),
    ({"kind": "fisheye", "width": 8, "height": 8}, "camera.kind"),
    ({"kind": "look_at", "width": 8, "height": 8, "eye": [1.0, 2.0]}, "camera.eye"),
])
def test_cameras_from_config_errors(cfg, field):
    """Bad camera configs name the field."""
    with pytest.raises(ConfigError) as exc:
        cameras_from_config(cfg)
    assert exc.value.field == field
