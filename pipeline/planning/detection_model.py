"""The informative planner's detection model and utility math (formulas: pipeline/planning/informative.py).

View quality q(v, c) of a camera pose for a symptom cluster, the expected information of a detect / no-detect
outcome I(p, q), and the utility of a set of views in which a cluster counts once at its best quality.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


INFORMATION_RULES = ("better_look", "relook")
TARGET_KINDS = ("instances", "clusters")


@dataclass(frozen=True)
class InformativeOptions:
    """The informative planner (`[planning.informative]`); see pipeline/planning/informative.py for the formulas.

    Defaults: tuned on random trees (`experiment --trees 0`, seeds 0-5, 30 views) only, see
    docs/results/tuning_informative_2026-12-17.md; the distance term is centred where the SIMULATED oracle
    still sees well (its distance factor halves at 0.8 m), not at the 0.25-0.45 m of the views near clusters.
    w_information = 3.0 (was 0.5) since issue 33: with instance targets, 0.5 let the unknown-space term win
    nearly every step, so single weak sightings (the oracle's bark false positives, the network's low scores)
    were never looked at again; tuned with `python -m benchmarks instances --harness 0-5 --config` on random
    trees 0-5 only (30 views, volumetric vs informative paired; docs/experiments.md, issue 33 section).

    Fields:
        detect_max: P(detect | real) of an ideal look (q = 1), in (false_alarm, 1].
        false_alarm: P(detect | not real), any look, in [0, 1).
        ideal_distance_m / distance_sigma_m: the distance term's centre and width, metres.
        incidence_floor: smallest incidence factor (a grazing or back-facing look still sees a little).
        occluded_factor: quality factor of a look whose ray to the cluster is blocked, in [0, 1].
        occlusion_tolerance_m: a hit closer to the cluster's centre than this is the cluster itself.
        w_volumetric, w_information, w_quality: weights of the three utility terms (>= 0).
        uncertain_min / uncertain_max: clusters with p in this range get views of their own.
        view_radius_min_m / view_radius_max_m: distance of those views from the cluster's centre, metres.
        views_per_cluster: views generated around each uncertain cluster.
        lookahead_top_k: best single views rescored with the lookahead (0 = plain greedy).
        lookahead_pool: second views considered for each of them.
        lookahead_discount: weight of the second view's marginal utility.
        information: how a view's detection information about a cluster is counted, given the looks taken:
            "better_look" = I(p, max(q, q_hist)) - I(p, q_hist) (only a better look than any taken informs);
            "relook" = I(p, q) * relook_decay ** n_good (p, the map's fused confidence, already holds the
            outcomes of the looks taken; n_good = looks taken with quality >= good_look_quality, so a cluster
            that stays uncertain after good looks stops drawing views).
        relook_decay: factor per good look taken ("relook"), in [0, 1].
        good_look_quality: the quality a look needs to count as good ("relook"), in [0, 1].
        unknown_reference_gain: the volumetric gain (mean unknown samples per ray) that scores 1 in the
            unknown-space term; None = the step's best gain (the term then always reaches 1, so the detection
            terms weigh the same early, when a view still uncovers much, and late, when little is left).
        targets: what the detection terms look at: "instances" = the map's symptom instances (P(real) =
            their P(exists), which rises with sightings and falls with clear views that missed them, so it
            moves with the network's confidences as with the oracle's), when the planner state carries them;
            "clusters" = the voxel clusters with P(real) = their mean fused confidence (the earlier rule: with
            the network's confidences, mostly above uncertain_max, it never fired). Without instances in the
            state, clusters either way.
        instance_uncertain_min / instance_uncertain_max: instances with P(exists) in this range are targets
            (one sighting by a confident detection gives about 0.7, two about 0.95: the prior 0.2 and the
            log-odds of pipeline/mapping/instances.py).
        unplaced_targets: instances that are not placed (only ambiguous-depth sightings along one line of
            sight, SymptomInstance.placed) are targets too, at their fused position on that line: a near look
            from another direction places them (on the network's tuning trees most ambiguous sightings come
            from views beyond 0.6 m). False: they are no targets (where to look is unknown; the rule before
            issue 33's session 6). True since then: random trees 700-715, network, 30 views, F1 t = 0.10
            0.797 -> 0.836 (paired +0.039, bootstrap [+0.016, +0.061], recall 0.753 -> 0.819;
            docs/experiments.md).
        w_time: utility per second of estimated arm travel time to the view (>= 0; 0 = no time cost beside
            the paper's alpha * distance).
        travel_speed_mps / travel_turn_rad_s: the estimate: t = max(|p_v - p_now| / travel_speed_mps,
            angle(R_now, R_v) / travel_turn_rad_s), seconds (the camera's straight move and turn at the
            arm's typical speeds; the real trajectory is planned only for the chosen view).
    """

    detect_max: float = 0.9
    false_alarm: float = 0.05
    ideal_distance_m: float = 0.5
    distance_sigma_m: float = 0.25
    incidence_floor: float = 0.2
    occluded_factor: float = 0.1
    occlusion_tolerance_m: float = 0.06
    w_volumetric: float = 1.0
    w_information: float = 3.0
    w_quality: float = 0.0
    uncertain_min: float = 0.05
    uncertain_max: float = 0.5
    view_radius_min_m: float = 0.25
    view_radius_max_m: float = 0.45
    views_per_cluster: int = 6
    lookahead_top_k: int = 0
    lookahead_pool: int = 32
    lookahead_discount: float = 0.5
    information: str = "relook"
    relook_decay: float = 0.5
    good_look_quality: float = 0.3
    unknown_reference_gain: float | None = None
    targets: str = "instances"
    instance_uncertain_min: float = 0.1
    instance_uncertain_max: float = 0.9
    w_time: float = 0.02
    unplaced_targets: bool = True
    travel_speed_mps: float = 0.25
    travel_turn_rad_s: float = 1.0

    def __post_init__(self) -> None:
        if not 0.0 <= self.false_alarm < self.detect_max <= 1.0:
            raise ValueError(f"false_alarm, detect_max: need 0 <= false_alarm < detect_max <= 1, got "
                             f"{self.false_alarm}, {self.detect_max}")
        for name in ("distance_sigma_m", "view_radius_min_m"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        if not self.view_radius_min_m <= self.view_radius_max_m:
            raise ValueError(f"view_radius_max_m: must be >= view_radius_min_m, got {self.view_radius_max_m}")
        if self.unknown_reference_gain is not None and not self.unknown_reference_gain > 0.0:
            raise ValueError(f"unknown_reference_gain: must be None or > 0, got {self.unknown_reference_gain}")
        if self.information not in INFORMATION_RULES:
            raise ValueError(f"information: must be one of {INFORMATION_RULES}, got {self.information!r}")
        if self.targets not in TARGET_KINDS:
            raise ValueError(f"targets: must be one of {TARGET_KINDS}, got {self.targets!r}")
        for name in ("travel_speed_mps", "travel_turn_rad_s"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)}")
        if not self.instance_uncertain_min <= self.instance_uncertain_max:
            raise ValueError(f"instance_uncertain_max: must be >= instance_uncertain_min, got "
                             f"{self.instance_uncertain_max}")
        for name in ("incidence_floor", "occluded_factor", "uncertain_min", "uncertain_max", "relook_decay",
                     "good_look_quality", "instance_uncertain_min", "instance_uncertain_max"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name}: must be in [0, 1], got {getattr(self, name)}")
        for name in ("w_volumetric", "w_information", "w_quality", "lookahead_discount", "occlusion_tolerance_m",
                     "w_time"):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        for name in ("views_per_cluster", "lookahead_top_k", "lookahead_pool"):
            v = getattr(self, name)
            if not isinstance(v, int) or v < 0:
                raise ValueError(f"{name}: must be an integer >= 0, got {v!r}")


# ---------------------------------------------------------------------------------------------- the math
def binary_entropy(p: np.ndarray) -> np.ndarray:
    """H(p) = -p log2 p - (1 - p) log2 (1 - p), bits, elementwise (exactly 0 at p = 0 and 1)."""
    from scipy.special import xlogy   # here: the planning options (InformativeOptions) load without scipy

    p = np.clip(np.asarray(p, dtype=np.float64), 0.0, 1.0)
    return -(xlogy(p, p) + xlogy(1.0 - p, 1.0 - p)) / math.log(2.0)


def detection_information(p_real: np.ndarray, quality: np.ndarray, options: InformativeOptions) -> np.ndarray:
    """I(p, q): expected information (bits) of one detect / no-detect outcome about a cluster being real,
    for P(real) p and view quality q (broadcast), under the detection model of the module docstring."""
    p = np.clip(np.asarray(p_real, dtype=np.float64), 0.0, 1.0)
    pfa = options.false_alarm
    pd = pfa + (options.detect_max - pfa) * np.clip(np.asarray(quality, dtype=np.float64), 0.0, 1.0)
    p_detect = p * pd + (1.0 - p) * pfa
    return binary_entropy(p_detect) - p * binary_entropy(pd) - (1.0 - p) * binary_entropy(np.full_like(pd, pfa))


def cluster_information(p_real: np.ndarray, quality: np.ndarray, q_history: np.ndarray,
                        options: InformativeOptions) -> np.ndarray:
    """(N, C) detection information (bits) of N candidate views about C clusters: p_real (C,), quality
    (N, C) of the candidates, q_history (H, C) of the H looks taken; counted by options.information
    (InformativeOptions)."""
    q = np.asarray(quality, dtype=np.float64)
    qh = np.asarray(q_history, dtype=np.float64)
    qh = qh.reshape(0, q.shape[1]) if qh.size == 0 else qh.reshape(-1, q.shape[1])
    if options.information == "relook":
        n_good = (qh >= options.good_look_quality).sum(axis=0)
        return detection_information(p_real[None], q, options) * (options.relook_decay ** n_good)[None]
    best = qh.max(axis=0) if len(qh) else np.zeros(q.shape[1])
    return detection_information(p_real[None], np.maximum(q, best[None]), options) \
        - detection_information(p_real[None], best[None], options)


def view_quality(T_map_cam: np.ndarray, centres: np.ndarray, axis_point: np.ndarray, half_fov_rad: float,
                 options: InformativeOptions, occluded: np.ndarray | None = None) -> np.ndarray:
    """q (N, C) of camera poses T_map_cam (N,4,4) for cluster centres (C,3), map frame; the surface normal
    of a cluster is the horizontal direction from the vertical line through axis_point (3,) to it;
    occluded (N, C) bool marks blocked looks (None: none). Formula in the module docstring."""
    T = np.asarray(T_map_cam, dtype=np.float64).reshape(-1, 4, 4)
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 3)
    to_c = c[None, :, :] - T[:, None, :3, 3]                       # (N, C, 3) camera -> cluster
    d = np.linalg.norm(to_c, axis=2)
    u = to_c / np.maximum(d, 1e-9)[..., None]
    f_dist = np.exp(-((d - options.ideal_distance_m) ** 2) / (2.0 * options.distance_sigma_m ** 2))
    cos_axis = np.einsum("nck,nk->nc", u, T[:, :3, 2])
    a = np.arccos(np.clip(cos_axis, -1.0, 1.0))
    f_axis = np.maximum(0.0, 1.0 - (a / half_fov_rad) ** 2)
    normal = c - np.asarray(axis_point, dtype=np.float64).reshape(3)
    normal[:, 2] = 0.0
    normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-9)[:, None]
    cos_inc = np.einsum("nck,ck->nc", -u, normal)
    f_inc = np.maximum(options.incidence_floor, cos_inc)
    q = f_dist * f_axis * f_inc
    if occluded is not None:
        q = np.where(occluded, q * options.occluded_factor, q)
    return q


def travel_time_s(T_now: np.ndarray, T_map_cam: np.ndarray, options: InformativeOptions) -> np.ndarray:
    """(N,) estimated arm travel time, seconds, from the camera pose T_now (4,4) to each of T_map_cam (N,4,4)
    (map frame): max(straight distance / travel_speed_mps, rotation angle / travel_turn_rad_s)."""
    T = np.asarray(T_map_cam, dtype=np.float64).reshape(-1, 4, 4)
    T0 = np.asarray(T_now, dtype=np.float64).reshape(4, 4)
    dist = np.linalg.norm(T[:, :3, 3] - T0[None, :3, 3], axis=1)
    cos_a = (np.einsum("ij,nij->n", T0[:3, :3], T[:, :3, :3]) - 1.0) / 2.0     # trace(R0^T R) = 1 + 2 cos a
    angle = np.arccos(np.clip(cos_a, -1.0, 1.0))
    return np.maximum(dist / options.travel_speed_mps, angle / options.travel_turn_rad_s)


def set_utility(vol_norm: np.ndarray, quality: np.ndarray, p_real: np.ndarray, q_history: np.ndarray,
                options: InformativeOptions) -> float | np.ndarray:
    """U(S) without the motion cost: vol_norm (..., S) normalised volumetric gains of the set's views,
    quality (..., S, C) their qualities for the C clusters, p_real (C,), q_history (C,) the best quality
    already seen. A cluster counts once, at its best quality over the set and the history, so a view earns
    detection information only by a better look than any taken: I(p, max(q_S, q_hist)) - I(p, q_hist) (the
    fused confidence p is no Bayesian posterior of the looks taken, so without this a cluster that stays
    uncertain would draw every view). Leading axes are a batch of sets (a float for one set)."""
    vol_norm, quality = np.asarray(vol_norm, dtype=np.float64), np.asarray(quality, dtype=np.float64)
    q_best = quality.max(axis=-2) if quality.shape[-2] else np.zeros(quality.shape[:-2] + p_real.shape)
    info = (detection_information(p_real, np.maximum(q_best, q_history), options)
            - detection_information(p_real, q_history, options)).sum(axis=-1)
    better = np.maximum(0.0, q_best - q_history).sum(axis=-1)
    u = options.w_volumetric * vol_norm.sum(axis=-1) + options.w_information * info + options.w_quality * better
    return float(u) if np.ndim(u) == 0 else u
