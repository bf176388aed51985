"""The informative planner on a real semantic map: symptom clusters as targets, views near uncertain ones,
only feasible answers, the same answer for the same seed."""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from pipeline.mapping.grid import SemanticOccupancyGrid
from pipeline.planning import PlannerConfig, PlannerState, StopDecision, ViewpointDecision, make_planner
from pipeline.planning.detection_model import InformativeOptions, view_quality
from pipeline.planning.geometry import paper_start_pose

from .test_planning_planners import HOME_Q, TREE1, RuleFeasibility, assert_accepted


def _map_with_an_uncertain_cluster(conf: float = 0.5) -> tuple[SemanticOccupancyGrid, np.ndarray]:
    """A bark wall at y = -1.0 seen from the start pose, with a crook patch (class 0) of confidence conf."""
    grid = SemanticOccupancyGrid(*TREE1)
    x, z = np.meshgrid(np.arange(-0.3, 0.3, 0.01), np.arange(0.9, 1.5, 0.01))
    pts = np.stack([x.ravel(), np.full(x.size, -1.0), z.ravel()], axis=1)
    patch = (np.abs(pts[:, 0] - 0.1) < 0.05) & (np.abs(pts[:, 2] - 1.2) < 0.05)
    cls = np.where(patch, 0, -1)
    grid.integrate(pts, cls, np.where(patch, conf, 0.9), np.zeros(len(pts), bool), paper_start_pose()[:3, 3])
    (cluster,) = grid.clusters()
    return grid, cluster.centroid


def test_informative_looks_at_the_uncertain_cluster_and_returns_only_feasible_poses():
    grid, centre = _map_with_an_uncertain_cluster()
    feas = RuleFeasibility(z_max=1.9)
    cfg = replace(PlannerConfig(), informative=InformativeOptions(w_volumetric=0.0, w_quality=0.0))
    planner = make_planner("informative", cfg, feas)
    d = planner.next_viewpoint(grid, PlannerState(paper_start_pose(), HOME_Q))
    assert isinstance(d, ViewpointDecision), d
    assert_accepted(d, feas)
    assert d.summary.generated["low_confidence"] == cfg.informative.views_per_cluster   # views near the cluster
    assert d.summary.generated["frontier"] > 0 and d.summary.generated["grid"] > 0
    # with only the detection term, the chosen view sees the cluster better than the start pose does
    q = view_quality(np.stack([d.T_map_cam, paper_start_pose()]), centre[None],
                     0.5 * (grid.roi_min + grid.roi_max), np.radians(17.5), cfg.informative)[:, 0]
    assert q[0] > q[1] and q[0] > 0.3, q
    assert "detection information" in d.reason


def test_same_seed_same_choice_and_a_certain_map_leaves_only_the_unknown_space():
    grid, _ = _map_with_an_uncertain_cluster()
    a = make_planner("informative", PlannerConfig(), RuleFeasibility()).next_viewpoint(
        grid, PlannerState(paper_start_pose(), HOME_Q))
    b = make_planner("informative", PlannerConfig(), RuleFeasibility()).next_viewpoint(
        grid, PlannerState(paper_start_pose(), HOME_Q))
    assert np.array_equal(a.T_map_cam, b.T_map_cam)
    sure, _ = _map_with_an_uncertain_cluster(conf=1.0)
    d = make_planner("informative", PlannerConfig(), RuleFeasibility()).next_viewpoint(
        sure, PlannerState(paper_start_pose(), HOME_Q))
    assert d.summary.generated["low_confidence"] == 0        # a certain cluster gets no views of its own


def test_informative_stops_when_nothing_is_reachable():
    grid, _ = _map_with_an_uncertain_cluster()
    d = make_planner("informative", PlannerConfig(), RuleFeasibility(z_max=-1.0)).next_viewpoint(
        grid, PlannerState(paper_start_pose(), HOME_Q))
    assert isinstance(d, StopDecision) and d.reason == "no_reachable_candidates"


def test_without_its_detection_terms_informative_picks_what_volumetric_picks():
    """The backbone: volumetric's candidates (the same generator stream: the views near clusters draw from
    their own) and volumetric's utility order, so the detection bonus is all that tells the two apart."""
    grid, _ = _map_with_an_uncertain_cluster()
    bare = replace(PlannerConfig(), informative=InformativeOptions(w_information=0.0, w_quality=0.0, w_time=0.0))
    vol = make_planner("volumetric", PlannerConfig(), RuleFeasibility())
    inf = make_planner("informative", bare, RuleFeasibility())
    T, q = paper_start_pose(), HOME_Q
    for i in range(3):
        a = vol.next_viewpoint(grid, PlannerState(T, q, iteration=i))
        b = inf.next_viewpoint(grid, PlannerState(T, q, iteration=i))
        assert isinstance(a, ViewpointDecision) and isinstance(b, ViewpointDecision)
        np.testing.assert_array_equal(a.T_map_cam, b.T_map_cam)
        assert b.summary.generated["low_confidence"] > 0          # it did generate views of its own
        T, q = a.T_map_cam, a.q_goal


class _Instance:
    """A symptom instance as the planner sees one (pipeline.mapping.instances.SymptomInstance's position_m and
    existence)."""

    def __init__(self, position_m, existence):
        self.position_m, self.existence = np.asarray(position_m, dtype=np.float64), float(existence)


def test_instances_are_the_targets_when_the_state_carries_them():
    """A map whose cluster is sure (confidence 1.0: the cluster rule has nothing to look at, as with the
    network's confidences) but whose instance there was seen once (P(exists) 0.6): the instance gets views of
    its own and, with only the detection terms, draws the view; a confirmed instance (0.99) draws none."""
    grid, centre = _map_with_an_uncertain_cluster(conf=1.0)
    feas = RuleFeasibility(z_max=1.9)
    only = replace(PlannerConfig(), informative=InformativeOptions(w_volumetric=0.0, w_time=0.0))
    start = PlannerState(paper_start_pose(), HOME_Q)
    by_clusters = make_planner("informative", only, feas).next_viewpoint(grid, start)
    assert by_clusters.summary.generated["low_confidence"] == 0 and "0 uncertain" in by_clusters.reason
    state = replace(start, instances=[_Instance(centre, 0.6)])
    d = make_planner("informative", only, feas).next_viewpoint(grid, state)
    assert isinstance(d, ViewpointDecision), d
    assert_accepted(d, feas)
    assert d.summary.generated["low_confidence"] == only.informative.views_per_cluster
    assert "1 instances, 1 uncertain" in d.reason
    q = view_quality(np.stack([d.T_map_cam, paper_start_pose()]), centre[None],
                     0.5 * (grid.roi_min + grid.roi_max), np.radians(17.5), only.informative)[:, 0]
    assert q[0] > q[1] and q[0] > 0.3, q
    sure = make_planner("informative", only, feas).next_viewpoint(grid, replace(start, instances=[
        _Instance(centre, 0.99)]))
    assert sure.summary.generated["low_confidence"] == 0
    unplaced = _Instance(centre, 0.3)
    unplaced.placed = False          # only ambiguous-depth sightings along one line of sight
    lost = make_planner("informative", replace(only, informative=replace(only.informative, unplaced_targets=False)),
                        feas).next_viewpoint(grid, replace(start, instances=[unplaced]))
    assert lost.summary.generated["low_confidence"] == 0 and "0 instances" in lost.reason
    # unplaced_targets (the default): a look from another direction is planned at its fused position
    tested = make_planner("informative", only, feas).next_viewpoint(grid, replace(start, instances=[unplaced]))
    assert isinstance(tested, ViewpointDecision) and "1 instances, 1 uncertain" in tested.reason
    assert tested.summary.generated["low_confidence"] == only.informative.views_per_cluster
    old_rule = replace(only, informative=replace(only.informative, targets="clusters"))
    assert make_planner("informative", old_rule, feas).next_viewpoint(grid, state).summary.generated[
        "low_confidence"] == 0


def test_travel_time_cost_prefers_the_nearer_of_two_equal_views():
    """Two candidates with the same gains, one a short move, one a long one: the time cost orders them."""
    from pipeline.planning.detection_model import travel_time_s

    o = InformativeOptions(travel_speed_mps=0.25, travel_turn_rad_s=1.0)
    T0 = np.eye(4)
    T = np.stack([np.eye(4)] * 3)
    T[1, :3, 3] = [0.5, 0.0, 0.0]                                          # 0.5 m straight: 2 s
    c, s = np.cos(np.pi / 2), np.sin(np.pi / 2)
    T[2, :3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]                      # 90 deg turn in place: pi/2 s
    np.testing.assert_allclose(travel_time_s(T0, T, o), [0.0, 2.0, np.pi / 2], atol=1e-9)
    grid, _ = _map_with_an_uncertain_cluster(conf=1.0)
    far = replace(PlannerConfig(), informative=InformativeOptions(w_time=0.0))
    near = replace(PlannerConfig(), informative=InformativeOptions(w_time=5.0))
    start = PlannerState(paper_start_pose(), HOME_Q)
    a = make_planner("informative", far, RuleFeasibility()).next_viewpoint(grid, start)
    b = make_planner("informative", near, RuleFeasibility()).next_viewpoint(grid, start)
    ta, tb = (travel_time_s(paper_start_pose(), d.T_map_cam[None], o)[0] for d in (a, b))
    assert tb < ta, (ta, tb)


def test_with_the_default_weights_an_instance_seen_once_draws_a_near_look():
    """Issue 33: with the default weights (unknown-space term included) two instances seen once each
    (P(exists) 0.6: one sighting, as the oracle's bark false positives and the network's weak detections are),
    7 cm apart on the wall, draw a view of their own, near and square-on, over the view that uncovers the
    most unknown space; at the old weight (w_information 0.5) the unknown space won and such instances were
    never looked at again (tuning trees 0-5: docs/experiments.md, issue 33)."""
    grid, centre = _map_with_an_uncertain_cluster(conf=1.0)
    feas = RuleFeasibility(z_max=1.9)
    state = PlannerState(paper_start_pose(), HOME_Q, instances=[
        _Instance(centre + [dx, 0.0, dz], 0.6) for dx, dz in ((0.0, 0.0), (0.06, 0.03))])
    d = make_planner("informative", PlannerConfig(), feas).next_viewpoint(grid, state)
    assert isinstance(d, ViewpointDecision), d
    assert d.summary.chosen_source == "low_confidence", d.reason
    assert np.linalg.norm(d.T_map_cam[:3, 3] - centre) <= PlannerConfig().informative.view_radius_max_m + 0.1
    old = replace(PlannerConfig(), informative=replace(PlannerConfig().informative, w_information=0.5))
    assert make_planner("informative", old, feas).next_viewpoint(grid, state).summary.chosen_source != "low_confidence"
