"""`python -m benchmarks motion`: IK solves/s, collision checks/s (ours vs coal's OcTree), and plan time to
reachable viewpoints in front of a tree-sized voxel map (goal: < 50 ms median).

The obstacle map is SYNTHETIC: a seeded trunk + canopy voxel cloud at 4 cm with the paper's tree-1 placement
(trunk 1.0 m along -y of the base footprint, ROI [-0.55, -1.55, 0.1] -> [0.55, -0.45, 2.0]).
The arm driver engineer's streaming-jitter rows join the table through `streaming_rows()`.

Options: --quick (fewer repetitions), --viewpoints N, --seed S.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.common import print_table
from robot_model import xarm6
from robot_model.collision import CollisionModel
from robot_model.geometry import ARM_CAPSULES
from robot_model.kinematics import RobotModel
from robot_model.motion import MotionPlanner, PlanningError

VOXEL_M = 0.04


def synthetic_tree_voxels(seed: int = 0, voxel_m: float = VOXEL_M) -> np.ndarray:
    """SIMULATED occupied voxel centres (N, 3) of a tree-sized obstacle: a 12 cm trunk from 0.1 to 0.9 m at
    (0, -1.0) and a sparse canopy ellipsoid (radii 0.45, 0.35, 0.55 m) centred at 1.35 m, footprint frame."""
    rng = np.random.default_rng(seed)
    g = np.arange(-0.6, 0.6 + 1e-9, voxel_m)
    gz = np.arange(0.1, 2.0 + 1e-9, voxel_m)
    X, Y, Z = np.meshgrid(g, g - 1.0, gz, indexing="ij")
    trunk = (X**2 + (Y + 1.0) ** 2 < 0.06**2 + 1e-9) & (Z < 0.9)
    ell = (X / 0.45) ** 2 + ((Y + 1.0) / 0.35) ** 2 + ((Z - 1.35) / 0.55) ** 2
    canopy = (ell < 1.0) & (rng.random(X.shape) < 0.12 + 0.25 * (ell > 0.7))
    occ = trunk | canopy
    return np.column_stack([X[occ], Y[occ], Z[occ]])


def _coal_rate(model: RobotModel, voxels: np.ndarray, Q: np.ndarray) -> float:
    """Checks/s of coal: the arm capsules (FK by pinocchio) vs coal.makeOctree of the same voxels
    (map obstacles only, i.e. a subset of our check's work)."""
    import coal
    import pinocchio as pin

    tree = coal.makeOctree(voxels, VOXEL_M)
    tree_obj = coal.CollisionObject(tree, coal.Transform3s())
    caps = []
    for c in ARM_CAPSULES:
        a, b = np.array(c.a), np.array(c.b)
        length = float(np.linalg.norm(b - a))
        z = (b - a) / length
        x = np.cross(z, [1.0, 0, 0]) if abs(z[0]) < 0.9 else np.cross(z, [0, 1.0, 0])
        x /= np.linalg.norm(x)
        R = np.column_stack([x, np.cross(z, x), z])
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, (a + b) / 2
        caps.append((model.model.getFrameId(xarm6.LINK_NAMES[c.link]), T, coal.Capsule(c.radius_m, length)))
    req, res = coal.CollisionRequest(), coal.CollisionResult()
    objs = [coal.CollisionObject(g, coal.Transform3s()) for _, _, g in caps]
    t0 = time.perf_counter()
    for q in Q:
        pin.framesForwardKinematics(model.model, model.data, q)
        for (fid, T, _), obj in zip(caps, objs):
            M = model.data.oMf[fid].homogeneous @ T
            obj.setTransform(coal.Transform3s(M[:3, :3], M[:3, 3]))
            res.clear()
            if coal.collide(obj, tree_obj, req, res):
                break
    return len(Q) / (time.perf_counter() - t0)


def viewpoints(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """n camera positions on a 0.5 m-from-trunk plane in front of the canopy, axes toward the trunk axis."""
    rng = np.random.default_rng(seed)
    P = np.column_stack([rng.uniform(-0.35, 0.35, n), np.full(n, -0.47), rng.uniform(0.85, 1.7, n)])
    target = np.column_stack([np.zeros(n), np.full(n, -1.0), P[:, 2] + rng.uniform(-0.2, 0.2, n)])
    A = target - P
    return P, A / np.linalg.norm(A, axis=1, keepdims=True)


def streaming_rows() -> list:
    """Rows [metric, value, unit, notes] from the arm driver's streaming-jitter benchmark, if it exists
    (`benchmarks/motion_streaming.py: streaming_rows() -> list`)."""
    try:
        from benchmarks.motion_streaming import streaming_rows as rows
    except ImportError:
        return []
    return rows()


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks motion", description=__doc__)
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--viewpoints", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    reps = 200 if args.quick else 2000

    model = RobotModel()
    cm = CollisionModel()
    planner = MotionPlanner(model, cm)
    cm.in_collision_batch(np.zeros((2, 6)))  # compile / load the numba cache
    rows: list[list] = []

    # IK: random reachable camera targets (free roll)
    rng = np.random.default_rng(args.seed)
    n_ik = max(20, reps // 20)
    Qt = rng.uniform(xarm6.JOINT_LOWER, xarm6.JOINT_UPPER, size=(n_ik, 6))
    targets = [model.fk_camera(q) for q in Qt]
    t0 = time.perf_counter()
    ok = sum(model.ik_camera(T[:3, 3], T[:3, 2]) is not None for T in targets)
    dt = time.perf_counter() - t0
    rows.append(["IK solves/s (random reachable targets, multi-seed DLS)", n_ik / dt, "1/s",
                 f"{ok}/{n_ik} solved"])

    # collision checks
    voxels = synthetic_tree_voxels(args.seed)
    Q = rng.uniform(xarm6.JOINT_LOWER, xarm6.JOINT_UPPER, size=(reps * 10, 6))
    for label, obstacles in (("no map", None), (f"tree map ({len(voxels)} voxels, SIMULATED)", voxels)):
        if obstacles is None:
            cm.clear_obstacles()
        else:
            cm.set_obstacles(obstacles, VOXEL_M)
        t0 = time.perf_counter()
        for q in Q[:reps]:
            cm.in_collision(q)
        single = reps / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        cm.in_collision_batch(Q)
        batch = len(Q) / (time.perf_counter() - t0)
        rows.append([f"collision checks/s, ours, single call, {label}", single, "1/s", "self+base+ground+map"])
        rows.append([f"collision checks/s, ours, batch, {label}", batch, "1/s", "numba, 1 thread"])
    try:
        rows.append(["collision checks/s, coal OcTree, single call, tree map", _coal_rate(model, voxels, Q[:reps]),
                     "1/s", "map only; pinocchio FK + 12 coal capsules"])
    except Exception as e:  # noqa: BLE001 - the comparison is optional
        rows.append(["collision checks/s, coal OcTree", "n/a", "", f"{type(e).__name__}: {e}"])

    # plans to reachable viewpoints in front of the tree
    cm.set_obstacles(voxels, VOXEL_M)
    P, A = viewpoints(args.viewpoints, args.seed)
    q_cur = xarm6.HOME_Q.copy()
    plan_s, ik_s, methods = [], [], {}
    unreachable = failed = 0
    for p, a in zip(P, A):
        t0 = time.perf_counter()
        q_goal = model.ik_camera(p, a, seeds=q_cur[None], accept=cm.is_valid)
        t1 = time.perf_counter()
        if q_goal is None:
            unreachable += 1
            continue
        ik_s.append(t1 - t0)
        try:
            t0 = time.perf_counter()
            traj = planner.plan(q_cur, q_goal)
            plan_s.append(time.perf_counter() - t0)
        except PlanningError:
            failed += 1
            continue
        methods[planner.last_info.method] = methods.get(planner.last_info.method, 0) + 1
        q_cur = traj.q[-1]
    if plan_s:
        ms = np.array(plan_s) * 1e3
        note = f"{len(plan_s)} plans; " + ", ".join(f"{k} {v}" for k, v in sorted(methods.items()))
        rows.append(["plan time to viewpoint (path + Ruckig), median", float(np.median(ms)), "ms", note])
        rows.append(["plan time to viewpoint (path + Ruckig), p95", float(np.percentile(ms, 95)), "ms",
                     f"{unreachable} IK-unreachable, {failed} plan failures"])
        rows.append(["IK to viewpoint with collision accept, median", float(np.median(ik_s) * 1e3), "ms", ""])
    rows.extend(streaming_rows())
    print_table("robot_model motion", ["metric", "value", "unit", "notes"], rows,
                packages=["pin", "coal", "ompl", "ruckig", "numba"])


if __name__ == "__main__":
    import sys

    main(sys.argv[1:])
