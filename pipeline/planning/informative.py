"""`informative`: a detection-aware next-best-view planner (ours, not the paper's).

The paper's planners score a view by the unknown space its rays cross (volumetric) plus, for semantic NBV, a
small term for low-confidence voxels their rays end on. This one treats every symptom of the map as a target
of its own that is real with probability p, and asks how much a view would confirm or reject it. Targets
(InformativeOptions.targets):

* "instances" (default, when PlannerState.instances is given): the map's symptom instances
  (pipeline/mapping/instances.py), p = P(exists): the log-odds of its sightings (each by the detector's
  score) and of the clear, near, square-on views that should have seen it and did not. So p is low after one
  weak sighting, high after several, and falls when good looks miss it, with the network's confidences as
  with the oracle's. Uncertain: p in [instance_uncertain_min, instance_uncertain_max]. An instance that is not
  placed (only ambiguous-depth sightings along one line of sight, SymptomInstance.placed) is a target only
  with unplaced_targets (at its fused position on that line, which a look from another direction tests);
  otherwise it is none (its centre is not where it is).
* "clusters": the voxel clusters (6-connected voxels of one symptom class, pipeline.mapping.clusters; never
  bark), p = their mean fused confidence; uncertain: p in [uncertain_min, uncertain_max]. The network's
  fused confidences lie mostly above uncertain_max, so with it these terms never fired (issue 33: informative
  picked exactly volumetric's views on every seed).

View quality of camera pose v for a cluster centred at c (map frame, metres), in [0, 1]:

    q(v, c) = f_dist * f_axis * f_inc * f_occ
    f_dist  = exp(-(d - ideal_distance_m)^2 / (2 distance_sigma_m^2)),   d = |c - p_v|
    f_axis  = max(0, 1 - (a / a_max)^2),  a = angle of c off the optical axis, a_max = half the smaller FOV
    f_inc   = max(incidence_floor, cos i), i = angle between the ray back to the camera and the surface
              normal, estimated as the horizontal direction from the ROI's vertical centre line to c (the
              map keeps no normals; an orchard tree's outer surfaces face outwards)
    f_occ   = occluded_factor if the map's ray from p_v to c stops at an occupied voxel more than
              occlusion_tolerance_m before c, else 1

Detection model: P(detect | real) = pfa + (detect_max - pfa) q, P(detect | not real) = pfa (false_alarm).
The expected information of the detect / no-detect outcome about "the cluster is real" (mutual information,
bits) is

    I(p, q) = H(p P_d + (1 - p) pfa) - p H(P_d) - (1 - p) H(pfa),   H the binary entropy.

Detection information of candidate v about cluster c, given the looks H already taken (PlannerState.history,
so a resumed run knows them), by InformativeOptions.information:

    "relook":      info(v, c) = I(p_c, q(v, c)) * relook_decay ** n_c,   n_c = looks in H with q >= good_look_quality
    "better_look": info(v, c) = I(p_c, max(q(v, c), q_c(H))) - I(p_c, q_c(H)),   q_c(H) = best quality in H

p_c, the map's fused confidence, already holds the outcomes of the looks taken (a false positive seen as
bark again decays and is erased, a real symptom seen again is boosted), so "relook" counts a look's full
information and only damps clusters that stay uncertain after good looks. Only uncertain clusters (p in
[uncertain_min, uncertain_max]) are targets; the others are settled.

Utility of candidate v (greedy; the backbone is volumetric NBV, the detection terms a bonus on it):

    U(v) = w_volumetric * g_v / g_ref + w_information * sum_c info(v, c) + w_quality * sum_c max(0, q(v, c) - q_c(H))
           - alpha / max(g_ref, 1) * |p_now - p_v| - w_time * t_travel(v)

t_travel(v), seconds: the arm's travel time to v, estimated as max(|p_v - p_now| / travel_speed_mps,
rotation angle / travel_turn_rad_s) (detection_model.travel_time_s), so a confirming look is worth a detour
only when its information pays for the time.

with g_v the volumetric gain (mean unknown samples per ray, pipeline.planning.gain) and g_ref =
unknown_reference_gain, or the step's best gain when that is None. With w_information = w_quality = w_time = 0
the order is volumetric NBV's (IG - alpha * distance, scaled by 1 / g_ref). A fixed g_ref lets the detection
bonus win only late in a run, when the views left uncover little. Optional one-step lookahead on the
detection terms (lookahead_top_k > 0): the lookahead_top_k best views are rescored by U(v) +
lookahead_discount * max over w of [B({v, w}) - B({v})], w among the top lookahead_pool, B the detection
bonus of a set in which a cluster counts once at its best quality (detection_model.set_utility, "better_look"
counting; marginal gains of a coverage-type set function: submodular greedy, Krause & Guestrin); the
unknown-space term is left out of it, as the unknown space two views see overlaps. Candidates are tried for feasibility in that order.

Candidates: the paper's midplane grid x spherical caps, hemisphere views around k-means centres of the
frontier voxels (coverage), and views at view_radius_min_m..view_radius_max_m (0.25-0.45 m) around each
uncertain target (near and square-on enough for the detector); the last are tagged "low_confidence" and drawn
from a generator of their own, so the frontier views are volumetric NBV's for the same map.
Stops when there are neither frontier voxels nor targets left to look at, or nothing is reachable or
feasible. Grounding: Zaenker et al. 2023 (arXiv 2303.03048), Burusa et al. 2023 (arXiv 2306.09801),
semantic mutual-information mapping (SSMI).
"""
from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Any

import numpy as np

from pipeline.planning.candidates import (
    SOURCE_FRONTIER,
    SOURCE_LOW_CONFIDENCE,
    CandidateSet,
    grid_with_caps,
    hemisphere_views,
)
from pipeline.planning.clustering import cluster_targets, sphere_prefilter
from pipeline.planning.config import PlanningConfig
from pipeline.planning.detection_model import (
    InformativeOptions,
    cluster_information,
    set_utility,
    travel_time_s,
    view_quality,
)
from pipeline.planning.feasibility import Feasibility, reachable_mask, workspace_sphere
from pipeline.planning.gain import InformationGain
from pipeline.planning.planner import (
    CandidateSummary,
    PlannerState,
    StopDecision,
    StopReason,
    ViewpointDecision,
    _ScoredPlanner,
    _reached_pose,
    _roi,
    _Timer,
    _voxel_points,
)


# ---------------------------------------------------------------------------------------------- the planner
class InformativePlanner(_ScoredPlanner):
    """Detection-aware NBV (`--planner informative`); see the module docstring."""

    name = "informative"

    def __init__(self, config: PlanningConfig, feasibility: Feasibility) -> None:
        self.config = config
        self.options: InformativeOptions = config.informative
        self.feasibility = feasibility
        self.gain = InformationGain(config.gain)
        cam = config.gain.camera
        self.half_fov_rad = math.radians(min(cam.hfov_deg, cam.vfov_deg)) / 2.0
        self.reset()

    def reset(self) -> None:
        super().reset()
        self._rng = np.random.default_rng(self.config.candidates.seed)
        self._rng_near = np.random.default_rng(self.config.candidates.seed + 1)

    def _targets(self, grid: Any, state: PlannerState) -> tuple[str, np.ndarray, np.ndarray, np.ndarray]:
        """(kind, centres (C, 3) map frame m, P(real) (C,), uncertain (C,) bool) of the detection terms'
        targets: the state's instances or the map's clusters (module docstring)."""
        io = self.options
        if io.targets == "instances" and state.instances is not None:
            inst = [i for i in state.instances if io.unplaced_targets or getattr(i, "placed", True)]
            centres = np.array([np.asarray(i.position_m, dtype=np.float64) for i in inst]).reshape(-1, 3)
            p = np.clip(np.array([float(i.existence) for i in inst], dtype=np.float64), 0.0, 1.0)
            return "instances", centres, p, (p >= io.instance_uncertain_min) & (p <= io.instance_uncertain_max)
        clusters = list(grid.clusters())
        centres = np.array([c.centroid for c in clusters], dtype=np.float64).reshape(-1, 3)
        p = np.clip(np.array([c.mean_confidence for c in clusters], dtype=np.float64), 0.0, 1.0)
        return "clusters", centres, p, (p >= io.uncertain_min) & (p <= io.uncertain_max)

    def _occluded(self, grid: Any, T: np.ndarray, centres: np.ndarray, candidate_q: np.ndarray) -> np.ndarray:
        """(N, C) bool: the map's ray from each camera to each cluster centre stops at an occupied voxel more
        than occlusion_tolerance_m before it (only pairs with candidate_q > 0 are cast)."""
        occ = np.zeros(candidate_q.shape, dtype=bool)
        ni, ci = np.nonzero(candidate_q > 0.0)
        if len(ni) == 0:
            return occ
        origins = T[ni, :3, 3]
        to_c = centres[ci] - origins
        dist = np.linalg.norm(to_c, axis=1)
        res = grid.cast_rays(np.ascontiguousarray(origins), np.ascontiguousarray(to_c / dist[:, None]),
                             float(dist.max()), self.config.gain.ray_step_m)
        hit_d = np.asarray(res.hit_distance_m, dtype=np.float64)
        occ[ni, ci] = np.asarray(res.hit, dtype=bool) & (hit_d < dist - self.options.occlusion_tolerance_m)
        return occ

    def _quality(self, grid: Any, T: np.ndarray, centres: np.ndarray, axis_point: np.ndarray) -> np.ndarray:
        """q (N, C) with occlusion: the geometric quality first, then the map's rays for the looks that
        could matter (q > 0)."""
        q = view_quality(T, centres, axis_point, self.half_fov_rad, self.options)
        return np.where(self._occluded(grid, T, centres, q), q * self.options.occluded_factor, q)

    def next_viewpoint(self, grid: Any, state: PlannerState) -> ViewpointDecision | StopDecision:
        timer = _Timer()
        summary = CandidateSummary()
        sel, opt, io = self.config.selection, self.config.candidates, self.options

        def stop(reason: str, detail: str) -> StopDecision:
            summary.timings_s = timer.finish()
            return StopDecision(reason, detail, summary)

        if sel.max_iterations is not None and state.iteration >= sel.max_iterations:
            return stop(StopReason.MAX_ITERATIONS, f"informative: {sel.max_iterations} viewpoints planned")
        t = time.perf_counter()
        layout = self._layout(grid, state)
        roi_min, roi_max = _roi(grid)
        axis_point = 0.5 * (roi_min + roi_max)
        kind, centres, p_real, is_uncertain = self._targets(grid, state)
        frontier = _voxel_points(grid, grid.frontier_voxels(include_occupied=sel.frontiers_include_occupied))
        if len(frontier) == 0 and len(centres) == 0:
            return stop(StopReason.NO_FRONTIERS, f"informative: no frontier voxels and no symptom {kind} left")
        sphere = workspace_sphere(self.feasibility)
        kept = frontier[sphere_prefilter(frontier, *(sphere if sphere else (None, None)), opt.sphere_margin_m)]
        summary.n_targets = (len(frontier) + len(centres), len(kept) + len(centres))
        f_centres = cluster_targets(kept, opt.voxels_per_cluster, opt.seed, opt.kmeans_max_iterations,
                                    opt.kmeans_tolerance_m)
        uncertain = centres[is_uncertain]
        summary.n_clusters = len(f_centres) + len(uncertain)
        near = replace(opt, view_radius_min_m=io.view_radius_min_m, view_radius_max_m=io.view_radius_max_m,
                       views_per_cluster=io.views_per_cluster)
        cands = CandidateSet.concatenate([
            grid_with_caps(layout.positions, self._R_ref, opt),
            hemisphere_views(f_centres, self._R_ref, opt, self._rng, SOURCE_FRONTIER),
            hemisphere_views(uncertain, self._R_ref, near, self._rng_near, SOURCE_LOW_CONFIDENCE)])
        summary.generated = cands.counts_by_source()
        if len(cands) == 0:
            return stop(StopReason.NO_CANDIDATES, "informative: no candidates generated")
        cands = cands.subset(np.flatnonzero(reachable_mask(self.feasibility, cands.T_map_cam)))
        summary.n_reachable = len(cands)
        t = timer.add("generation", t)
        if len(cands) == 0:
            return stop(StopReason.NO_REACHABLE, "informative: none of the candidates is reachable")

        T = cands.T_map_cam
        vol = self.gain.compute(grid, T).volumetric
        g_ref = float(vol.max()) if io.unknown_reference_gain is None else io.unknown_reference_gain
        vol_norm = vol / g_ref if g_ref > 0 else np.zeros_like(vol)
        q = self._quality(grid, T, centres, axis_point)                               # (N, C)
        hist = np.asarray(state.history, dtype=np.float64).reshape(-1, 4, 4)
        q_hist_all = self._quality(grid, hist, centres, axis_point) if len(hist) and len(centres) \
            else np.zeros((0, len(centres)))
        q_hist = q_hist_all.max(axis=0) if len(q_hist_all) else np.zeros(len(centres))
        # (N, C); only the uncertain clusters are targets (the others are settled: looks at them tell little
        # and each detection adds map noise)
        info = np.where(is_uncertain[None], cluster_information(p_real, q, q_hist_all, io), 0.0)
        better = np.maximum(0.0, q - q_hist[None])
        bonus = io.w_information * info.sum(1) + io.w_quality * better.sum(1)
        score = io.w_volumetric * vol_norm + bonus
        # motion cost on the normalised scale: alpha per metre against the raw unknown-space gain, as volumetric
        dist = np.linalg.norm(T[:, :3, 3] - np.asarray(state.T_map_cam)[None, :3, 3], axis=1)
        travel = travel_time_s(state.T_map_cam, T, io)
        utility = score - self.config.gain.alpha / max(g_ref, 1.0) * dist - io.w_time * travel
        order = np.argsort(-utility, kind="stable")
        summary.best_gain = float(score.max())
        summary.best_utility = float(utility.max())
        if io.lookahead_top_k and len(centres):
            # the second look's marginal *detection* utility only: unknown space seen by two views overlaps,
            # so adding their gains would only push the best unknown-space view down the order
            head, pool = order[:io.lookahead_top_k], order[:io.lookahead_pool]
            ahead = np.empty(len(head))
            for k, i in enumerate(head):
                others = pool[pool != i]
                single = set_utility(np.zeros(1), q[[i]], p_real, q_hist, io)
                pairs = set_utility(np.zeros((len(others), 2)),
                                    np.stack([np.broadcast_to(q[i], q[others].shape), q[others]], axis=1),
                                    p_real, q_hist, io)          # (P,): {i, j} for every j of the pool
                ahead[k] = utility[i] + io.lookahead_discount * (float(pairs.max()) - single if len(others) else 0.0)
            order = np.concatenate([head[np.argsort(-ahead, kind="stable")], order[io.lookahead_top_k:]])
        t = timer.add("gain", t)

        pick = self._first_feasible(cands, order, score, utility, score, state, summary, timer, t, None)
        if pick is None:
            return stop(StopReason.NO_FEASIBLE, f"informative: no feasible candidate among {summary.n_attempted} "
                                                f"tried ({len(order)} scored)")
        i = pick.index
        summary.timings_s = timer.finish()
        return ViewpointDecision(
            T[i].copy(), pick.q_goal, float(score[i]), float(utility[i]),
            f"informative: rank {pick.rank} of {len(order)} (source {summary.chosen_source}, unknown "
            f"{vol_norm[i]:.2f}, detection information {info[i].sum() if info.size else 0.0:.3f} bits, "
            f"better looks {better[i].sum() if better.size else 0.0:.2f}, travel {travel[i]:.1f} s, "
            f"{len(centres)} {kind}, {int(is_uncertain.sum())} uncertain)",
            summary, _reached_pose(self.feasibility, pick.q_goal))
