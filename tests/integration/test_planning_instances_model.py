"""The informative planner's detection terms fire with the trained network's confidences (issue 33).

Real parts: SIMULATED stereo renders of random tree 7 from the paper's start pose and the views volumetric NBV
picks, SGBM, the shipped network (models/symptom_fcn_sim.onnx) as the detector, the semantic map and the
symptom-instance layer built from its detections. The arm is a rule double (tests/pipeline/planning): every
candidate above the ground is feasible, so the planners' orders are compared, not the robot's reach.

At each of three steps the same map and instance layer are planned on by volumetric NBV and three informative
variants: with the earlier rule (voxel clusters, P(real) = fused confidence) and no travel cost it picks
exactly volumetric's view, as on every seed of the issue's runs (the network's confidences leave no cluster
uncertain); planning on the instances there are uncertain targets, the default planner's views differ from
volumetric's, and with only the detection terms it looks at an uncertain instance from near.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from pipeline.planning import PlannerConfig, PlannerState, ViewpointDecision, make_planner
from pipeline.planning.detection_model import InformativeOptions
from pipeline.planning.geometry import paper_start_pose
from tests.pipeline.planning.test_planning_planners import RuleFeasibility


@pytest.mark.slow
def test_informative_choices_differ_from_volumetric_with_the_network_detector():
    from calib.stereo_model import load_rig_stereo_model
    from mocks.sim.benchmark_trees import random_tree
    from mocks.sim.renderer import StereoRenderer
    from models import SIM_SYMPTOM_DETECTOR
    from pipeline.inspection import view_camera
    from pipeline.mapping.grid import SemanticOccupancyGrid
    from pipeline.mapping.instances import InstanceMap
    from pipeline.perception import Perception, PerceptionConfig, StereoFrame
    from pipeline.perception.yolo_seg import YoloSegOptions

    sm = load_rig_stereo_model()
    tree = random_tree(7)
    perception = Perception(PerceptionConfig(detector="model",
                                             yolo=YoloSegOptions(model_path=str(SIM_SYMPTOM_DETECTOR))), sm)
    grid = SemanticOccupancyGrid(np.asarray(tree.roi_min), np.asarray(tree.roi_max))
    layer = InstanceMap()
    base = PlannerConfig()
    variants = {
        "clusters_rule": replace(base, informative=InformativeOptions(targets="clusters", w_time=0.0)),
        "default": base,
        "detection_only": replace(base, informative=InformativeOptions(w_volumetric=0.0, w_time=0.0)),
    }
    T, q, history, scores = paper_start_pose(), np.zeros(6), [], []
    differs = near_looks = 0
    with StereoRenderer(tree, sm) as renderer:
        for k in range(3):
            f = renderer.render(T, noise_seed=k)
            res = perception.process(StereoFrame(k, k, f.left, f.right, T, f.instance_ids_left, f.instances,
                                                 simulated=True))
            c = res.cloud
            grid.integrate(c.points_map, c.class_ids, c.confidences, c.free_only, c.origin_map)
            layer.update(k, res.observations, view_camera(res), grid)
            scores += [d.score for d in res.detections]
            history.append(T)
            state = PlannerState(T, q, iteration=k, history=list(history), instances=list(layer.instances))
            vol = make_planner("volumetric", base, RuleFeasibility()).next_viewpoint(grid, state)
            got = {n: make_planner("informative", cfg, RuleFeasibility()).next_viewpoint(grid, state)
                   for n, cfg in variants.items()}
            assert all(isinstance(d, ViewpointDecision) for d in (vol, *got.values()))
            # the finding, reproduced: the cluster rule has no uncertain target and adds nothing
            assert "0 uncertain" in got["clusters_rule"].reason
            np.testing.assert_array_equal(got["clusters_rule"].T_map_cam, vol.T_map_cam)
            if layer.instances:
                uncertain = [i for i in layer.instances if (i.placed or base.informative.unplaced_targets)
                             and base.informative.instance_uncertain_min <= i.existence
                             <= base.informative.instance_uncertain_max]
                assert f"{len(uncertain)} uncertain" in got["default"].reason
                if uncertain:
                    d = got["detection_only"]
                    assert d.summary.chosen_source == "low_confidence", d.reason
                    dist = min(np.linalg.norm(d.T_map_cam[:3, 3] - i.position_m) for i in uncertain)
                    near_looks += dist <= base.informative.view_radius_max_m + 1e-6
            differs += not np.array_equal(got["default"].T_map_cam, vol.T_map_cam)
            T, q = vol.T_map_cam, vol.q_goal
    assert scores and max(scores) > base.informative.uncertain_max     # the network's confident detections
    assert layer.instances, "the network found nothing: no instance to plan on"
    assert near_looks >= 1 and differs >= 1, (near_looks, differs)
