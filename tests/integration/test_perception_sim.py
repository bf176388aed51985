"""Full perception chain on SIMULATED captures: the renderer's raw distorted pair of benchmark tree 1 ->
calib rectification -> SGBM -> oracle detector -> semantic cloud; a visible symptom's points must lie at its
ground-truth position."""
from __future__ import annotations

import numpy as np
import pytest

from calib.stereo_model import load_rig_stereo_model
from mocks.sim.benchmark_trees import benchmark_tree
from mocks.sim.renderer import StereoRenderer, look_at
from pipeline.perception import OracleOptions, Perception, PerceptionConfig, StereoFrame

pytestmark = pytest.mark.slow  # tree generation + Embree rendering + numba warm-up: ~10 s


@pytest.fixture(scope="module")
def sim():
    tree = benchmark_tree(1)
    renderer = StereoRenderer(tree, load_rig_stereo_model(), 720, 540)  # half resolution keeps the test fast
    # detection made certain (the noise model has its own tests): this test is about geometry
    cfg = PerceptionConfig(oracle=OracleOptions(p_detect_max=1.0, detect_quality_exponent=1e-9,
                                                confusion_max=0.0, fp_rate_per_image=0.0))
    yield tree, renderer, Perception(cfg, renderer.stereo_model)
    renderer.close()


@pytest.mark.parametrize("symptom_id", [2, 4])  # a shepherd's crook and a canker of sim tree 1
def test_visible_symptom_points_lie_at_ground_truth(sim, symptom_id):
    tree, renderer, perception = sim
    s = tree.instance(symptom_id)
    gt = np.asarray(s.position, dtype=np.float64)
    T = look_at(gt + 0.5 * np.asarray(s.facing), gt)  # 0.5 m in front of its visible side
    f = renderer.render(T, noise_seed=symptom_id)
    frame = StereoFrame(capture_id=symptom_id, stamp_ns=0, left=f.left, right=f.right, T_map_cam=T,
                        instance_ids=f.instance_ids_left, instance_classes=f.instances, simulated=True)
    result = perception.process(frame)
    dets = [i for i, d in enumerate(result.detections) if d.instance_id == symptom_id]
    assert len(dets) == 1, [d.instance_id for d in result.detections]
    det = result.detections[dets[0]]
    assert det.simulated and det.class_id == s.class_id
    cloud = result.cloud
    of_symptom = (result.instance_map.reshape(-1)[cloud.pixel_index] == dets[0]) & ~cloud.free_only
    pts = cloud.points_map[of_symptom]
    assert len(pts) >= 50
    assert np.all(cloud.class_ids[of_symptom] == s.class_id)
    dist = np.linalg.norm(pts - gt, axis=1)
    print(f"symptom {symptom_id}: {len(pts)} points, centroid {np.linalg.norm(pts.mean(0) - gt) * 100:.2f} cm "
          f"from GT, median {np.median(dist) * 100:.2f} cm, size {s.size_m * 100:.1f} cm")
    assert np.linalg.norm(pts.mean(axis=0) - gt) < 0.02
    # the points belong to the symptom itself: within its extent of the GT point (plus 1 cm of stereo error)
    assert np.percentile(dist, 90) < s.size_m / 2 + 0.01


def test_background_rays_of_a_simulated_capture_never_create_occupied_voxels(sim):
    """Integrate one capture into the semantic occupancy grid: every occupied voxel holds a measured endpoint;
    voxels reached only by free-only rays (no disparity / beyond range) stay free."""
    from pipeline.mapping.config import MapConfig
    from pipeline.mapping.grid import SemanticOccupancyGrid

    tree, renderer, perception = sim
    s = tree.instance(5)
    gt = np.asarray(s.position, dtype=np.float64)
    T = look_at(gt + 0.6 * np.asarray(s.facing), gt)
    f = renderer.render(T, noise_seed=11)
    result = perception.process(StereoFrame(0, 0, f.left, f.right, T, f.instance_ids_left, f.instances, True))
    cloud = result.cloud
    assert cloud.free_only.sum() > 1000 and (~cloud.free_only).sum() > 1000  # both kinds present
    # a map whose range exceeds the cloud's, so no measured endpoint is cut to free space by the map itself
    cfg = MapConfig(max_range_m=perception.cfg.cloud.max_range_m + 0.5)
    grid = SemanticOccupancyGrid(tree.roi_min, tree.roi_max, cfg)
    grid.integrate(cloud.points_map, cloud.class_ids, cloud.confidences, cloud.free_only, cloud.origin_map)
    res = grid.resolution_m
    key = lambda p: {tuple(k) for k in np.floor(p / res).astype(np.int64)}  # noqa: E731
    occupied = key(grid.occupied_voxel_centers())
    measured = key(cloud.points_map[~cloud.free_only])
    free_endpoints = key(cloud.points_map[cloud.free_only]) - measured
    assert occupied, "the capture must occupy some voxels"
    assert occupied <= measured
    centre = lambda k: (np.array(k) + 0.5) * res  # noqa: E731
    in_roi = {k for k in free_endpoints if np.all(centre(k) >= tree.roi_min) and np.all(centre(k) <= tree.roi_max)}
    assert in_roi, "some free-only endpoints must fall inside the ROI for this check to mean anything"
    assert not (in_roi & occupied)
