"""The instance layer with synthetic observations: fragments become one instance, two sides of one symptom are
one instance, two symptoms 0.12 m apart stay two; existence rises with sightings and falls with views that
should have seen an instance (negative evidence through the map's ray cast); class by evidence."""
from __future__ import annotations

import math

import numpy as np
import pytest

from pipeline.mapping.grid import SemanticOccupancyGrid
from pipeline.mapping.instances import InstanceMap, InstanceOptions, Observation, ViewCamera

RNG_SEED = 7
FX = FY = 340.0
W, H = 448, 336


def look_at(eye, target) -> np.ndarray:
    """T_map_cam of a camera at `eye` looking at `target` (z forward, y down, world z up)."""
    eye, target = np.asarray(eye, float), np.asarray(target, float)
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def camera(eye, target) -> ViewCamera:
    return ViewCamera(FX, FY, (W - 1) / 2, (H - 1) / 2, W, H, look_at(eye, target))


def observe(cam: ViewCamera, p, class_id=0, score=0.8, rng=None, sigma_z=0.008, sigma_xy=0.004, extent=0.015,
            box_half_px=10.0) -> Observation:
    """A synthetic observation of the point p from camera cam: noise drawn from (and covariance equal to) the
    stereo geometry's camera-frame sigmas plus the extent term, as perception/observation.py models it."""
    T = cam.T_map_cam
    R = T[:3, :3]
    noise = np.zeros(3) if rng is None else rng.normal(0, [sigma_xy, sigma_xy, sigma_z])
    mu = np.asarray(p, float) + R @ noise
    S = R @ np.diag([sigma_xy ** 2 + extent ** 2, sigma_xy ** 2 + extent ** 2, sigma_z ** 2 + extent ** 2]) @ R.T
    uv, _ = cam.project(mu[None])
    u, v = uv[0]
    return Observation(class_id, score, mu, S, (u - box_half_px, v - box_half_px, u + box_half_px, v + box_half_px),
                       50)


def test_fragments_of_one_symptom_become_one_instance():
    """A symptom seen in 4 views, each time as 2 or 3 fragments 2-3 cm apart (masks split by a twig), is one
    instance at the symptom, whatever the view."""
    rng = np.random.default_rng(RNG_SEED)
    p = np.array([0.1, -1.0, 1.0])
    layer = InstanceMap()
    for k, eye in enumerate([(0.1, -1.5, 1.0), (0.25, -1.45, 1.05), (-0.05, -1.45, 0.95), (0.1, -1.5, 1.15)]):
        cam = camera(eye, p)
        frags = [p + off for off in rng.uniform(-0.015, 0.015, size=(2 + k % 2, 3))]
        layer.update(k, [observe(cam, f, rng=rng) for f in frags], cam)
        assert len(layer.instances) == 1, f"view {k}: {len(layer.instances)} instances"
    inst = layer.instances[0]
    assert np.linalg.norm(inst.position_m - p) < 0.02
    assert len(inst.views()) == 4
    assert inst.existence > 0.95


def test_fragments_in_separate_views_that_started_two_instances_are_merged():
    """Two fragments 4 cm apart seen in different views, with an association gate too tight to join them
    (3 cm): the second starts an instance of its own, and the merge step joins the two."""
    p = np.array([0.0, -1.0, 1.0])
    layer = InstanceMap(InstanceOptions(gate_distance_m=0.03))   # force two starts
    cam0, cam1 = camera((0, -1.5, 1.0), p), camera((0.2, -1.45, 1.0), p)
    layer.update(0, [observe(cam0, p + [-0.02, 0, 0])], cam0)
    layer.update(1, [observe(cam1, p + [0.02, 0, 0])], cam1)
    assert len(layer.instances) == 1
    assert np.linalg.norm(layer.instances[0].position_m - p) < 0.01


def test_a_symptom_seen_from_two_sides_is_one_instance():
    """A canker on a 3 cm branch seen from the front and from the back: each side's surface is 1.5 cm from the
    centre (opposite ways along the line of sight); one instance, at the middle."""
    rng = np.random.default_rng(RNG_SEED)
    p = np.array([0.2, -1.0, 1.1])
    layer = InstanceMap()
    front, back = (0.2, -1.5, 1.1), (0.2, -0.5, 1.1)
    for k in range(6):
        eye = front if k % 2 == 0 else back
        cam = camera(eye, p)
        toward = np.asarray(eye) - p
        surface = p + 0.015 * toward / np.linalg.norm(toward)
        layer.update(k, [observe(cam, surface, class_id=1, rng=rng)], cam)
    assert len(layer.instances) == 1
    inst = layer.instances[0]
    assert inst.class_id == 1
    assert np.linalg.norm(inst.position_m - p) < 0.015
    assert inst.existence > 0.95


@pytest.mark.parametrize("classes", [(0, 0), (0, 1)])
def test_two_symptoms_012_m_apart_stay_two(classes):
    """Two symptoms 0.12 m apart (same class, or a crook beside a canker as on the benchmark trees), seen
    together in 8 views with stereo-sized noise and 1.5 cm fragment jitter: two instances, each at its own."""
    rng = np.random.default_rng(RNG_SEED)
    a, b = np.array([0.0, -1.0, 1.0]), np.array([0.12, -1.0, 1.0])
    layer = InstanceMap()
    for k in range(8):
        eye = (0.06 + 0.15 * math.cos(k), -1.5, 1.0 + 0.1 * math.sin(k))
        cam = camera(eye, (a + b) / 2)
        obs = [observe(cam, q + rng.uniform(-0.015, 0.015, 3), class_id=c, rng=rng) for q, c in zip((a, b), classes)]
        layer.update(k, obs, cam)
    assert len(layer.instances) == 2
    got = sorted(layer.instances, key=lambda i: i.position_m[0])
    assert np.linalg.norm(got[0].position_m - a) < 0.02 and np.linalg.norm(got[1].position_m - b) < 0.02
    assert [i.class_id for i in got] == list(classes)


def test_existence_rises_with_sightings_and_falls_when_a_clear_view_misses():
    """One sighting leaves an instance uncertain; a second raises it; views that look straight at it from
    0.5 m without a detection lower it, each by ln((1 - p_detect) / (1 - p_false))."""
    opt = InstanceOptions()
    p = np.array([0.0, -1.0, 1.0])
    layer = InstanceMap(opt)
    cam = camera((0, -1.5, 1.0), p)
    layer.update(0, [observe(cam, p, score=0.5)], cam)
    e1 = layer.instances[0].existence
    expect = math.log(opt.prior / (1 - opt.prior)) + math.log(0.5 / opt.false_alarm_prob)
    assert layer.instances[0].log_odds == pytest.approx(expect)
    layer.update(1, [observe(cam, p, score=0.5)], cam)
    e2 = layer.instances[0].existence
    assert e2 > e1
    layer.update(2, [], cam)
    e3 = layer.instances[0].existence
    miss = math.log((1 - opt.detect_prob) / (1 - opt.false_alarm_prob))
    assert layer.instances[0].log_odds == pytest.approx(expect + math.log(0.5 / opt.false_alarm_prob) + miss)
    assert e3 < e2
    assert layer.instances[0].misses == {2}


def test_no_negative_evidence_out_of_view_too_far_or_occluded():
    """A view that cannot have seen the instance leaves it as it was: it looks away, it is beyond the
    detector's range, or (the map's ray cast) a wall of occupied voxels stands between."""
    p = np.array([0.0, -1.0, 1.0])
    layer = InstanceMap()
    cam = camera((0, -1.5, 1.0), p)
    layer.update(0, [observe(cam, p)], cam)
    lo = layer.instances[0].log_odds
    layer.update(1, [], camera((0, -1.5, 1.0), (1.5, -1.5, 1.0)))          # looks away
    layer.update(2, [], camera((0, -2.2, 1.0), p))                          # 1.2 m away
    grid = SemanticOccupancyGrid([-0.5, -1.6, 0.5], [0.5, -0.5, 1.5])
    # a wall at y = -1.25: a planar cloud seen from the camera, integrated as hits
    ys, zs = np.meshgrid(np.linspace(-0.3, 0.3, 40), np.linspace(0.7, 1.3, 40))
    wall = np.stack([ys.ravel(), np.full(ys.size, -1.25), zs.ravel()], axis=1)
    for _ in range(2):
        grid.integrate(wall, np.full(len(wall), -1, np.int32), np.full(len(wall), 0.3, np.float32),
                       np.zeros(len(wall), bool), np.array([0, -1.5, 1.0]))
    layer.update(3, [], cam, grid)                                          # occluded by the wall
    assert layer.instances[0].log_odds == pytest.approx(lo)
    assert layer.instances[0].misses == set()
    empty = SemanticOccupancyGrid([-0.5, -1.6, 0.5], [0.5, -0.5, 1.5])
    layer.update(4, [], cam, empty)                                         # clear view: a miss
    assert layer.instances[0].misses == {4}


def test_class_by_accumulated_evidence():
    """Wrong-class sightings of low score among confident right ones do not flip the class, and do not start
    a second instance (cross-class association within cross_class_gate_m)."""
    p = np.array([0.0, -1.0, 1.0])
    layer = InstanceMap()
    cam = camera((0, -1.5, 1.0), p)
    for k, (c, s) in enumerate([(1, 0.9), (0, 0.35), (1, 0.8), (0, 0.3), (1, 0.85)]):
        layer.update(k, [observe(cam, p, class_id=c, score=s)], cam)
    assert len(layer.instances) == 1
    inst = layer.instances[0]
    assert inst.class_id == 1 and inst.class_prob > 0.95


def test_reprojection_gate_rejects_an_observation_whose_box_does_not_hold_the_instance():
    """An observation close in 3D but whose 2D box lies elsewhere in the image is not associated with the
    instance (merging, which has no image to check, is kept out of this test by a tiny merge distance)."""
    p = np.array([0.0, -1.0, 1.0])
    layer = InstanceMap(InstanceOptions(merge_distance_m=0.01))
    cam = camera((0, -1.5, 1.0), p)
    layer.update(0, [observe(cam, p)], cam)
    o = observe(cam, p + [0.03, 0, 0])
    far_box = Observation(o.class_id, o.score, o.position_m, o.cov_m2, (10.0, 10.0, 20.0, 20.0), o.pixels)
    layer.update(1, [far_box], cam)
    assert len(layer.instances) == 2


def test_round_trip_and_determinism():
    """to_dict/from_dict restores the same layer; the same inputs give the same layer."""
    p, q = np.array([0.0, -1.0, 1.0]), np.array([0.15, -1.0, 1.05])

    def build():
        r = np.random.default_rng(RNG_SEED)
        layer = InstanceMap()
        for k in range(5):
            cam = camera((0.05 * k, -1.5, 1.0), p)
            layer.update(k, [observe(cam, p, rng=r), observe(cam, q, class_id=1, rng=r)], cam)
        return layer

    a, b = build(), build()
    assert a.to_dict() == b.to_dict()
    c = InstanceMap.from_dict(a.to_dict())
    for x, y in zip(a.instances, c.instances):
        assert np.allclose(x.position_m, y.position_m) and x.log_odds == pytest.approx(y.log_odds)
        assert x.class_id == y.class_id


def test_options_checked():
    with pytest.raises(ValueError, match="prior"):
        InstanceOptions(prior=0.001)
    with pytest.raises(ValueError, match="gate_distance_m"):
        InstanceOptions(gate_distance_m=0)


def ambiguous(cam: ViewCamera, p, depth_offset_m: float, class_id=0, score=0.8, sigma_long=0.5,
              sigma_lat=0.016) -> Observation:
    """An observation of p from cam whose depth is wrong by depth_offset_m along the line of sight and whose
    covariance (as perception/observation.py gives an ambiguous depth) is long along it."""
    eye = cam.T_map_cam[:3, 3]
    r = (np.asarray(p, float) - eye) / np.linalg.norm(np.asarray(p, float) - eye)
    mu = np.asarray(p, float) + depth_offset_m * r
    S = sigma_lat ** 2 * (np.eye(3) - np.outer(r, r)) + sigma_long ** 2 * np.outer(r, r)
    uv, _ = cam.project(mu[None])
    u, v = uv[0]
    return Observation(class_id, score, mu, S, (u - 10, v - 10, u + 10, v + 10), 5)


def test_an_ambiguous_sighting_joins_the_instance_its_line_of_sight_passes_through():
    """A symptom placed by three views; a fourth view's detection of it took a twig's depth 0.4 m nearer
    (beyond every hard bound) but is long along its line of sight: it joins the instance, which stays where
    it was, instead of starting a displaced one."""
    p = np.array([0.0, -1.0, 1.0])
    layer = InstanceMap()
    for k, eye in enumerate([(0, -1.5, 1.0), (0.2, -1.45, 1.0), (-0.2, -1.45, 1.05)]):
        cam = camera(eye, p)
        layer.update(k, [observe(cam, p)], cam)
    cam = camera((0.1, -1.6, 1.2), p)
    layer.update(3, [ambiguous(cam, p, -0.4)], cam)
    assert len(layer.instances) == 1
    inst = layer.instances[0]
    assert len(inst.views()) == 4 and inst.placed
    assert np.linalg.norm(inst.position_m - p) < 0.005


def test_ambiguous_sightings_alone_are_not_placed_until_two_directions_cross():
    """One ambiguous sighting (0.3 m too far): an instance that is not placed, capped below the reporting
    confidence, and no negative evidence from a view that looks at its (wrong) centre. A second ambiguous
    sighting from 90 degrees away (0.2 m too near) meets it where the two lines of sight cross: placed, at
    the symptom."""
    p = np.array([0.0, -1.0, 1.0])
    opt = InstanceOptions()
    layer = InstanceMap(opt)
    cam0 = camera((0, -1.5, 1.0), p)
    layer.update(0, [ambiguous(cam0, p, 0.3)], cam0)
    inst = layer.instances[0]
    assert not inst.placed and inst.existence <= opt.unplaced_max_existence + 1e-9
    look = camera((0.0, -0.2, 1.0), inst.position_m)     # 0.5 m straight at the wrong centre, sees nothing
    layer.update(1, [], look)
    assert not layer.instances[0].misses
    cam2 = camera((0.5, -1.0, 1.0), p)
    layer.update(2, [ambiguous(cam2, p, -0.2)], cam2)
    assert len(layer.instances) == 1
    inst = layer.instances[0]
    assert inst.placed and np.linalg.norm(inst.position_m - p) < 0.01
    assert inst.existence > opt.unplaced_max_existence


def test_the_calibrated_evidence_not_the_score_drives_existence():
    p = np.array([0.0, -1.0, 1.0])
    cam = camera((0, -1.5, 1.0), p)
    raw, low, high = InstanceMap(), InstanceMap(), InstanceMap()
    o = observe(cam, p, score=0.4)
    raw.update(0, [o], cam)
    low.update(0, [Observation(o.class_id, o.score, o.position_m, o.cov_m2, o.box_xyxy, o.pixels, 0.1)], cam)
    high.update(0, [Observation(o.class_id, o.score, o.position_m, o.cov_m2, o.box_xyxy, o.pixels, 0.95)], cam)
    e = [m.instances[0].existence for m in (low, raw, high)]
    assert e[0] < e[1] < e[2]
    assert InstanceMap.from_dict(high.to_dict()).instances[0].existence == pytest.approx(e[2])
