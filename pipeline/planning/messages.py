"""Planner decisions as bus messages (`topics.PLAN_VIEWPOINT`, blightscout.ViewpointPlan; `topics.PLAN_VIEWS`,
foxglove.PosesInFrame of the views chosen so far, for Foxglove, Rerun and ROS tools)."""
from __future__ import annotations

from bus import messages as m
import numpy as np

from bus.convert import pose_to_msg
from pipeline.planning.planner import StopDecision, ViewpointDecision


def decision_to_msg(decision: ViewpointDecision | StopDecision, viewpoint: int, planner: str,
                    stamp_ns: int) -> m.ViewpointPlan:
    """ViewpointPlan for one planning step: the chosen pose (map frame; the reached pose when known), joint
    goal (rad), gain, utility, reason, the reported top candidates and the step's planning time."""
    msg = m.ViewpointPlan(stamp_ns=int(stamp_ns), viewpoint=int(viewpoint), planner=planner)
    s = decision.summary
    msg.planning_time_s = float(s.timings_s.get("total", 0.0))
    if isinstance(decision, StopDecision):
        msg.stop = True
        msg.reason = f"{decision.reason}: {decision.detail}"
    else:
        msg.stop = False
        msg.reason = decision.reason
        T = decision.T_map_cam_reached if decision.T_map_cam_reached is not None else decision.T_map_cam
        pose_to_msg(T, msg.pose)
        msg.joint_goal.extend(float(v) for v in decision.q_goal)
        msg.gain = float(decision.gain)
        msg.utility = float(decision.utility)
    for c in s.top:
        cm = msg.candidates.add()
        pose_to_msg(c.T_map_cam, cm.pose)
        cm.gain, cm.utility, cm.source = float(c.gain), float(c.utility), c.source
        cm.feasible = bool(c.feasible)
    return msg


def planned_views_msg(T_map_cams: list[np.ndarray], stamp_ns: int, frame_id: str = "map") -> m.PosesInFrame:
    """foxglove.PosesInFrame of camera poses (4x4 T_map_cam, optical frame: z along the view), oldest first."""
    msg = m.PosesInFrame(frame_id=frame_id)
    msg.timestamp.FromNanoseconds(int(stamp_ns))
    for T in T_map_cams:
        pose_to_msg(T, msg.poses.add())
    return msg
