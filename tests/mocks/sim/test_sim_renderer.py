"""mocks.sim.renderer: raw distorted rays, depth vs ray-mesh distance, instance ids and occlusion,
the flash model, and rectification of the rendered pair with the real StereoModel (same row)."""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from calib.stereo_model import StereoModel, load_rig_stereo_model
from mocks.sim.benchmark_trees import benchmark_tree
from mocks.sim.renderer import (RenderOptions, StereoRenderer, look_at, pixel_ray_directions,
                                scaled_camera_info)
from mocks.sim.tree import SimTree

W, H = 720, 540


@pytest.fixture(scope="module")
def rig() -> StereoModel:
    return load_rig_stereo_model()


@pytest.fixture(scope="module")
def tree() -> SimTree:
    return benchmark_tree(1)


@pytest.fixture(scope="module")
def renderer(tree, rig):
    r = StereoRenderer(tree, rig, W, H, RenderOptions(noise_std_dn=0.0))
    yield r
    r.close()


def _front_of(tree: SimTree, iid: int, dist: float) -> np.ndarray:
    s = tree.instance(iid)
    return look_at(s.position + dist * s.facing, s.position)


def test_pixel_rays_reproject_to_their_pixels(rig):
    info = scaled_camera_info(rig.left, W, H)
    d = pixel_ray_directions(info)
    assert d.shape == (W * H, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    idx = np.random.default_rng(0).choice(len(d), 500, replace=False)
    uv, _ = cv2.projectPoints(d[idx].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), info.K, info.D)
    expect = np.stack([idx % W, idx // W], axis=1)
    np.testing.assert_allclose(uv.reshape(-1, 2), expect, atol=1e-3)


def test_scaled_camera_info_matches_the_stereo_models_convention(rig):
    info = scaled_camera_info(rig.left, 448, 224)
    k = rig.rectified_intrinsics(448, 224)
    np.testing.assert_allclose([info.P[0, 0], info.P[1, 1], info.P[0, 2], info.P[1, 2]], [k.fx, k.fy, k.cx, k.cy])
    right = scaled_camera_info(rig.right, 448, 224)
    assert StereoModel(info, right).baseline_m == pytest.approx(rig.baseline_m)
    assert scaled_camera_info(rig.left, rig.width, rig.height) is rig.left


def test_output_types_shapes_and_determinism(renderer, tree):
    T = look_at([0.0, -0.35, 1.1], [0.0, -1.0, 1.0])
    a = renderer.render(T)
    b = renderer.render(T)
    assert a.simulated and a.left.dtype == np.uint8 and a.left.shape == (H, W, 3) and a.right.shape == (H, W, 3)
    assert a.depth_left.dtype == np.float32 and a.depth_left.shape == (H, W)
    assert a.instance_ids_left.dtype == np.int32 and a.instance_ids_left.shape == (H, W)
    assert a.instances == tree.instance_classes
    for k in ("left", "right", "depth_left", "instance_ids_left"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    np.testing.assert_allclose(a.T_map_rightoptical, T @ renderer.T_left_right)
    # Instance pixels are on surfaces; the background (no hit) is dark.
    ids = a.instance_ids_left
    assert np.all(np.isfinite(a.depth_left[ids >= 0]))
    bg = ~np.isfinite(a.depth_left)
    assert bg.mean() > 0.05 and a.left[bg].max() <= RenderOptions().background_dn * 1.1 + 1


def _moller_trumbore(origin: np.ndarray, direction: np.ndarray, tris: np.ndarray) -> float:
    """Nearest positive ray parameter against all triangles (independent of Embree), float64."""
    v0, v1, v2 = tris[:, 0], tris[:, 1], tris[:, 2]
    e1, e2 = v1 - v0, v2 - v0
    p = np.cross(direction, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-14
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = origin - v0
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ direction) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    hit = ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 1e-9)
    return float(t[hit].min()) if hit.any() else np.inf


def test_depth_agrees_with_an_independent_ray_mesh_intersection(renderer, tree):
    T = look_at([0.1, -0.4, 1.0], [0.0, -1.0, 0.9])
    f = renderer.render(T)
    rays = pixel_ray_directions(renderer.left_info)
    rng = np.random.default_rng(1)
    tris = tree.mesh.triangles
    hits = np.flatnonzero(np.isfinite(f.depth_left.ravel()))
    misses = np.flatnonzero(~np.isfinite(f.depth_left.ravel()))
    for i in rng.choice(hits, 25, replace=False):
        d_map = T[:3, :3] @ rays[i]
        t = _moller_trumbore(T[:3, 3], d_map, tris)
        assert f.depth_left.ravel()[i] == pytest.approx(t * rays[i, 2], abs=2e-4)
    for i in rng.choice(misses, 5, replace=False):
        t = _moller_trumbore(T[:3, 3], T[:3, :3] @ rays[i], tris)
        assert not np.isfinite(t) or t * rays[i, 2] > RenderOptions().max_range_m


def test_a_symptom_in_view_has_pixels_and_one_behind_the_trunk_has_none(renderer, tree):
    # Tree 1's id 9 is a canker on the trunk, facing out; id 2 a crook.
    for iid in (9, 2):
        f = renderer.render(_front_of(tree, iid, 0.35))
        assert (f.instance_ids_left == iid).sum() > 100
    # Canker 9 from behind (the trunk between camera and lesion); crook 2 from the far side of the trunk,
    # on the line through the trunk's axis.
    s9, s2 = tree.instance(9), tree.instance(2)
    axis2 = np.array([*tree.trunk_xy, s2.position[2]])
    for s, eye in ((s9, s9.position - 0.35 * s9.facing), (s2, axis2 + 0.5 * (axis2 - s2.position))):
        T_behind = look_at(eye, s.position)
        f = renderer.render(T_behind)
        # The GT point projects inside the image, at a finite depth nearer than the symptom: occluded.
        p_cam = np.linalg.inv(T_behind) @ np.append(s.position, 1.0)
        uv, _ = cv2.projectPoints(p_cam[None, :3], np.zeros(3), np.zeros(3), renderer.left_info.K,
                                  renderer.left_info.D)
        u, v = np.round(uv.ravel()).astype(int)
        assert 0 <= u < W and 0 <= v < H
        assert f.depth_left[v, u] < p_cam[2] - 0.01
        assert (f.instance_ids_left == s.id).sum() == 0, f"symptom {s.id} seen through the trunk"


def test_flash_model_follows_the_papers_falloff(renderer, tree):
    o = RenderOptions()
    z = np.array([0.0, 0.3, 0.75, 1.5, 3.0])
    np.testing.assert_allclose(o.flash_factor(z), 0.1 + 2.5 * np.exp(-6 * np.minimum(z / 1.5, 1) ** 2))
    # The same lesion seen head-on from 0.3 m and 0.9 m: mean brightness scales with the flash factor.
    means = {}
    for dist in (0.3, 0.9):
        f = renderer.render(_front_of(tree, 9, dist))
        m = f.instance_ids_left == 9
        means[dist] = (f.left[m].astype(float).mean(), float(np.median(f.depth_left[m])))
    ratio = means[0.3][0] / means[0.9][0]
    expect = o.flash_factor(means[0.3][1]) / o.flash_factor(means[0.9][1])
    assert ratio == pytest.approx(expect, rel=0.2)
    assert ratio > 2.5


def test_rendered_pair_rectifies_to_the_same_rows_with_the_expected_disparity(renderer):
    sm = renderer.stereo_model
    T = look_at([0.03, -0.45, 1.0], [0.0, -1.0, 0.95])  # the trunk 0.55 m ahead
    f = renderer.render(T)
    lr, rr = sm.rectify_pair(f.left, f.right)
    gl = cv2.cvtColor(lr, cv2.COLOR_RGB2GRAY).astype(np.float32)
    gr = cv2.cvtColor(rr, cv2.COLOR_RGB2GRAY).astype(np.float32)
    rays = pixel_ray_directions(renderer.left_info)
    depth = f.depth_left
    # Raw left pixels on smooth surfaces (depth varies < 5 mm in a 21x21 window) with texture.
    finite = np.where(np.isfinite(depth), depth, 100.0)
    dmax = cv2.dilate(finite, np.ones((21, 21)))
    dmin = cv2.erode(finite, np.ones((21, 21)))
    cand = np.argwhere((dmax - dmin < 0.005) & (finite < 2.0))
    cand = cand[(cand[:, 0] > 40) & (cand[:, 0] < H - 40) & (cand[:, 1] > 150) & (cand[:, 1] < W - 40)]
    assert len(cand) > 200
    rng = np.random.default_rng(2)
    k = sm.rectified_intrinsics()
    R_l = sm.left.R
    checked = good = 0
    for v, u in cand[rng.choice(len(cand), 60, replace=False)]:
        p_left = rays[v * W + u] * depth[v, u] / rays[v * W + u, 2]
        z_rect = (R_l @ p_left)[2]
        d_expect = k.fx * sm.baseline_m / z_rect
        ul, vl = sm.rectify_points(np.array([[u, v]], float)).ravel()
        ul, vl = int(round(ul)), int(round(vl))
        patch = gl[vl - 7:vl + 8, ul - 7:ul + 8]
        if patch.shape != (15, 15) or patch.std() < 3:
            continue
        u0 = int(round(ul - d_expect)) - 12
        if u0 - 7 < 0:
            continue
        search = gr[vl - 7 - 4:vl + 8 + 4, u0 - 7:u0 + 8 + 24]
        res = cv2.matchTemplate(search, patch, cv2.TM_CCOEFF_NORMED)
        dy, dx = np.unravel_index(np.argmax(res), res.shape)
        checked += 1
        row_offset = dy - 4
        disparity = ul - (u0 + dx)
        good += (row_offset == 0) and abs(disparity - d_expect) <= 1.5
    print(f"rectification: {good}/{checked} patches on the same row at the expected disparity")
    assert checked >= 20
    assert good >= 0.85 * checked, f"{good}/{checked} patches matched on the same row at the expected disparity"


def test_bad_pose_is_rejected(renderer):
    with pytest.raises(ValueError, match="T_map_leftoptical"):
        renderer.render(np.eye(3))
    with pytest.raises(ValueError, match="which"):
        renderer.render_camera("middle", np.eye(4))
    with pytest.raises(ValueError, match="threads"):
        RenderOptions(threads=0)


def test_gt_positions_are_on_the_rendered_symptom_pixels(renderer, tree):
    """Seen head-on from 0.3 m, the pixel where each GT position projects shows that very instance at
    the GT's depth."""
    info = renderer.left_info
    for s in tree.instances:
        T = _front_of(tree, s.id, 0.3)
        cam = renderer.render_camera("left", T)
        p_cam = (np.linalg.inv(T) @ np.append(s.position, 1.0))[:3]
        uv, _ = cv2.projectPoints(p_cam[None], np.zeros(3), np.zeros(3), info.K, info.D)
        u, v = np.round(uv.ravel()).astype(int)
        win = cam.instance_ids[v - 1:v + 2, u - 1:u + 2]
        assert (win == s.id).any(), f"symptom {s.id}: GT pixel ({u}, {v}) shows {np.unique(win)}"
        assert abs(float(np.median(cam.depth[v - 1:v + 2, u - 1:u + 2])) - p_cam[2]) < 0.006


def test_warm_up_compiles_the_shading_kernels(renderer):
    """After warm_up() the numba kernels a capture needs exist for the argument types a render passes, so the
    first capture does not wait for a compile (which took over 30 s on a loaded machine with a cold cache)."""
    from mocks.sim import renderer as renderer_module

    renderer.warm_up()
    assert renderer_module._shade.signatures and renderer_module._rotate_rays.signatures
    n_before = len(renderer_module._shade.signatures)
    renderer.render(look_at((0.0, -0.2, 1.0), (0.0, -1.0, 1.0)))
    assert len(renderer_module._shade.signatures) == n_before  # the capture reused warm_up's compilation
