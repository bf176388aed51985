"""`blightscout row`: one run that inspects a row of trees (issue 35).

The loop, per tree of the row plan (pipeline/row/stops.py), in driving order:

1. stow the arm (arm/goal to [mobile_base] stow_q_deg over the bus; the drivers node's interlock refuses any
   drive with the arm elsewhere);
2. drive the base to the tree's stop: the stop's row-frame pose, taken into the odometry frame through the
   current correction row<-odom (DriversNode.base: the interlocked base);
3. re-localize: the marker on the tree's trunk (known row-frame pose) seen from the base gives the base's
   row pose; the odometry error (where odometry put the base minus where the marker says it is) is reported
   and the correction row<-odom reset. In simulation the sighting is mocks/sim/row.py `sight_marker`
   (SIMULATED: true pose + noise); on real hardware no marker detector is wired yet and odometry is used as it
   is (said in the output);
4. inspect the tree with the existing inspection loop (blightscout/app.py run_inspection, attached to this
   run's drivers), in the footprint frame of the stop as re-localized, into trees/<tree id>/ (a complete
   inspection run directory: its own report, symptoms, journal);
5. commit the tree to the row journal (row.jsonl) and go on.

A tree's outputs (its map, symptoms, plots and report.html: 16-32 s of wall time on the loaded 2-core VM) are
written behind the robot: as soon as its inspection loop has ended (run_inspection outputs_behind), the row stows
and drives on, and one worker thread (the row's `outputs` executor: one tree's outputs at a time, so matplotlib
is never drawn from two threads) writes them while the base drives and the next tree's views run. The tree is
committed to row.jsonl only once they are complete. A thread, not a process: this process holds Zenoh sessions,
and it never forks after one exists. On Linux that thread can run [run] outputs_nice nice increments below the
process (a thread's own nice value, `lower_thread_priority`; default 0: 10 measured no gain in robot time, the GIL
stays shared, docs/experiments.md session 6). After a stop, the outputs still behind draw their plots only within
[run] interrupt_outputs_budget_s (pipeline/report/budget.py PlotBudget `stop`), so the row ends within seconds.

The row's own drivers node runs the arm, trigger board, cameras and the base for the whole row; with
simulated cameras its renderer draws the whole SIMULATED row (mocks/sim/row.py) from the base's TRUE pose
(the simulated Husky's) times the arm's camera pose, so odometry drift moves the robot in the simulated world
exactly as it would in an orchard.

Resume (`--resume ROW_DIR`): trees committed to row.jsonl are kept; a tree whose stop was committed but not its
inspection resumes that inspection at its last committed view (the tree run's own journal) from the same stop;
a tree whose views were all done but whose outputs were not (killed behind the next tree) has them written
(run.json "loop_ended": no view more, though the base may stand at a later stop by then), then is committed.
In simulation a restarted SIMULATED Husky is put back at the last committed true pose.

Outputs (pipeline/row/outputs.py): symptoms.csv / symptoms.json (row frame, tree_id; from the trees' symptom
instances), clusters.csv (the same from the trees' paper voxel clusters, kept beside), trees.csv, report.html,
and with --compare changes.csv.
"""
from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from blightscout.config import AppConfig
from pipeline.row.frame import Pose2, localize_from_landmark, map_odom, odom_correction, stop_pose
from pipeline.row.stops import RowPlan, TreeStop

log = logging.getLogger(__name__)

JOURNAL = "row.jsonl"
#: the default simulated row's spacing range (m): high-density apple is planted 0.6-1.5 m apart; the simulated
#: trees' canopies reach about +-0.55 m from the trunk, so neighbours' branches overlap below 1.1 m
DEFAULT_SPACING_M = (0.8, 1.2)
#: where a tree's planner gains (RowRun.own_region): "tree" = its own part of its box, between the half-way
#: planes to the neighbours' trunks; "roi" = its whole box, the neighbours' overlapping canopies included
GAIN_REGIONS = ("tree", "roi")
GAIN_REGION = "tree"
#: what may end a tree's inspection before its budget: "paper" = also the paper's stop rule (the popped
#: candidate's gain below the absolute [planning.selection] min_information_gain, calibrated on a tree alone
#: in its box); "budget" = only the row's view / time budget and the information stop (relative to the tree's
#: own peak gain) and a planner with no candidate left
TREE_STOPS = ("paper", "budget")
TREE_STOP = "budget"
#: [run] overlap of a row's trees unless the user's file or --set says otherwise (blightscout/commands/row.py):
#: the arm moves to the next view while this one is processed and the one after is planned (pipeline/overlap.py;
#: docs/experiments.md, session 5: the same per-tree F1 within the draws' scatter, a third less robot time)
OVERLAP = "one_view_behind"
#: a tree's outputs written behind the next stow, drive and views (module docstring); False: before the row
#: stows (the row before session 6; `python -m benchmarks row --outputs-now` measures it beside)
OUTPUTS_BEHIND = True


def lower_thread_priority(increment: int) -> int | None:
    """Lower the calling thread's CPU priority by `increment` nice steps (Linux: setpriority on the thread's own
    id sets that thread's nice value alone; threads it starts later inherit it). Returns the thread's nice value
    after, or None where a thread has no nice value of its own (other platforms) or increment is 0."""
    import sys

    if not increment or not sys.platform.startswith("linux") or not hasattr(os, "setpriority"):
        return None
    tid = threading.get_native_id()
    try:
        nice = min(19, os.getpriority(os.PRIO_PROCESS, tid) + increment)
        os.setpriority(os.PRIO_PROCESS, tid, nice)
        return os.getpriority(os.PRIO_PROCESS, tid)
    except OSError:       # a sandbox that forbids it: the outputs run at the process's priority
        return None


def outputs_executor(nice: int) -> Any:
    """The row's `outputs` worker (module docstring): one thread, named tree-outputs_0, lowered by `nice`."""
    from concurrent.futures import ThreadPoolExecutor

    return ThreadPoolExecutor(max_workers=1, thread_name_prefix="tree-outputs",
                              initializer=lower_thread_priority, initargs=(nice,))


def default_plan(n_trees: int, seed: int = 0, spacing_m: tuple[float, float] = DEFAULT_SPACING_M) -> RowPlan:
    """The SIMULATED default row: benchmark trees 1-5 first, then random trees (seeds 1000 + 100 seed + k),
    trunk spacing drawn uniformly from `spacing_m` (seeded), trees on the robot's right."""
    if not 1 <= n_trees <= 200:
        raise ValueError(f"--trees: must be 1-200, got {n_trees}")
    rng = np.random.default_rng([seed, 0x20E])
    trees, x = [], 0.0
    for k in range(n_trees):
        if k:
            x = round(x + float(rng.uniform(*spacing_m)), 3)
        spec = f"benchmark:{k + 1}" if k < 5 else f"random:{1000 + 100 * seed + k}"
        trees.append(TreeStop(f"T{k + 1:02d}", x, spec))
    return RowPlan("SIMULATED row", "right", 1.0, tuple(trees))


# ---------------------------------------------------------------------------------------------- journal
class RowJournal:
    """row.jsonl: one JSON object per line, appended and fsynced as each happens: "segment" (a process starts or
    resumes the row), "stop" (the base is at a tree and re-localized: the poses), "tree" (its inspection ended:
    the result). The truth of how far a row got."""

    def __init__(self, row_dir: Path):
        self.path = Path(row_dir) / JOURNAL
        self._lock = threading.Lock()      # the row's thread and its outputs worker both append

    def append(self, **rec: Any) -> None:
        rec.setdefault("time", time.time())
        with self._lock, open(self.path, "a") as f:
            f.write(json.dumps(rec, default=float) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def records(self) -> list[dict]:
        if not self.path.exists():
            return []
        out = []
        for line in self.path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError:     # a line cut by kill -9: the record never happened
                break
        return out

    def trees(self) -> dict[str, dict]:
        """tree id -> {"stop": its last stop record, "tree": its last tree record (or absent)}."""
        out: dict[str, dict] = {}
        for r in self.records():
            if r.get("event") in ("stop", "tree"):
                out.setdefault(r["tree_id"], {})[r["event"]] = r
                if r["event"] == "stop":
                    out[r["tree_id"]].pop("tree", None)
        return out


# ---------------------------------------------------------------------------------------------- results
@dataclass
class TreeOutcome:
    """One tree of the row as committed: where the base stopped, how far odometry was off, the inspection."""

    tree_id: str
    state: str
    views: int = 0
    seconds: dict[str, float] = field(default_factory=dict)
    odom_error_m: float | None = None
    relocalization_error_m: float | None = None
    tree_map_f1: float | None = None


@dataclass
class RowResult:
    state: str
    reason: str
    row_dir: Path
    trees_done: int
    trees: int
    symptoms: int
    trees_per_hour: float | None
    changes: dict[str, int] | None = None


def _pose_of(p: Any) -> Pose2:
    return Pose2(float(p.x), float(p.y), float(p.yaw))


def _tree_config(cfg: AppConfig, views: int, hub: str, tree_id: str,
                 region: tuple[np.ndarray, np.ndarray] | None = None, paper_stop: bool = True) -> AppConfig:
    """The per-tree inspection's config: the row's, attached to the row's drivers, with the tree's view budget;
    `region` (lo, hi in the stop's footprint frame, metres): the planner's gain region ([planning.gain]
    region_min_m / region_max_m: the tree's own part of its box, RowRun.own_region), None = the whole box;
    paper_stop False: the paper's stop rule (popped candidate's gain below [planning.selection]
    min_information_gain) off, min_information_gain 0 (TREE_STOP "budget")."""
    sections = dict(cfg.sections)
    pl = cfg.planning
    if region is not None:
        gain = dataclasses.replace(pl.gain, region_min_m=tuple(float(v) for v in region[0]),
                                   region_max_m=tuple(float(v) for v in region[1]))
        pl = dataclasses.replace(pl, gain=gain)
    if not paper_stop:
        pl = dataclasses.replace(pl, selection=dataclasses.replace(pl.selection, min_information_gain=0.0))
    sections["planning"] = pl
    sections["run"] = dataclasses.replace(cfg.run, viewpoints=views, drivers="attach", name=tree_id,
                                          attach_timeout_s=max(cfg.run.attach_timeout_s, 20.0))
    sections["bus"] = dataclasses.replace(cfg.bus, hub=hub)
    # --ros2: the row's own bridge mirrors every tree's topics from the row's bus, one ROS node for the whole row
    sections["ros2"] = dataclasses.replace(cfg.ros2, enabled=False)
    return AppConfig(sections, cfg.source, cfg.base)


def _box_in(T: Pose2, lo, hi) -> tuple[np.ndarray, np.ndarray]:
    """The axis-aligned box of box [lo, hi] moved by the planar transform T (corners' bounds)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    c = T.apply(corners)
    return c.min(0), c.max(0)


class RowRun:
    """One process's part of a row run (module docstring). `run()` returns a RowResult."""

    def __init__(self, cfg: AppConfig, row_dir: Path, plan: RowPlan, views: int, resume: bool = False,
                 compare: Path | None = None, progress: bool = True, stop_event: threading.Event | None = None,
                 on_fault: Any = None, seed: int = 0, gain_region: str | None = None, tree_stop: str | None = None,
                 outputs_behind: bool = OUTPUTS_BEHIND):
        self.cfg, self.row_dir, self.plan, self.views = cfg, Path(row_dir), plan, views
        self.outputs_behind = outputs_behind
        self.gain_region = GAIN_REGION if gain_region is None else gain_region
        if self.gain_region not in GAIN_REGIONS:
            raise ValueError(f"gain_region: must be one of {GAIN_REGIONS}, got {gain_region!r}")
        self.tree_stop = TREE_STOP if tree_stop is None else tree_stop
        if self.tree_stop not in TREE_STOPS:
            raise ValueError(f"tree_stop: must be one of {TREE_STOPS}, got {tree_stop!r}")
        self.resume, self.compare, self.progress = resume, compare, progress
        self.stop_event = stop_event or threading.Event()
        self.on_fault = on_fault
        self.journal = RowJournal(self.row_dir)
        self.simulated = cfg.drivers.cameras == "sim"
        self.rng = np.random.default_rng([seed, 0x10C])
        self.sim_row = None
        # the trees' outputs behind the robot (module docstring): one worker, in order; the futures not yet drained
        self.outputs: Any = None
        self.behind: list[Any] = []
        self.owner: Any = None
        self._commit_lock = threading.Lock()   # run.json's next_tree, updated from both threads

    def say(self, text: str) -> None:
        if self.progress:
            print(text, flush=True)

    # ------------------------------------------------------------------ geometry of the plan
    def trunk_footprint(self, k: int) -> tuple[float, float]:
        """Where the tree's trunk is seen from its ideal stop (footprint frame): the simulated tree's own trunk
        (benchmark tree 5 stands 0.37 m ahead), else (0, -standoff) (the tree to the robot's right)."""
        if self.sim_row is not None:
            t = self.sim_row.trees[k].tree.trunk_xy
            return (float(t[0]), float(t[1]))
        return (0.0, -self.plan.standoff_m)

    def stop_of(self, k: int) -> Pose2:
        return stop_pose(self.plan.trees[k].trunk_row_xy, self.trunk_footprint(k), self.plan.side)

    def marker_of(self, k: int) -> Pose2:
        """The trunk marker's planar pose in the row frame: at the trunk, facing along the stop's heading."""
        x, y = self.plan.trees[k].trunk_row_xy
        return Pose2(x, y, self.stop_of(k).yaw)

    def roi_of(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The tree's inspection box in the row frame (the simulated tree's ROI moved to its stop; on a real
        row a 1.1 m x 1.1 m x 1.9 m box around the trunk)."""
        if self.sim_row is not None:
            t = self.sim_row.trees[k].tree
            return _box_in(self.stop_of(k), t.roi_min, t.roi_max)
        x, y = self.plan.trees[k].trunk_row_xy
        return np.array([x - 0.55, y - 0.55, 0.1]), np.array([x + 0.55, y + 0.55, 2.0])

    def own_region(self, k: int, localized: Pose2) -> tuple[np.ndarray, np.ndarray]:
        """The tree's own part of its inspection box, in the footprint frame of its stop as re-localized
        (`localized` = row<-footprint), metres: the box (roi_of) cut along the row at the half-way planes to
        the neighbours' trunks (x_row = (x_k-1 + x_k) / 2 and (x_k + x_k+1) / 2; the first and the last tree
        keep their outer side). The planner gains only here (GAIN_REGION "tree"): the neighbours' symptoms
        and wood beyond the planes are their own stops' to inspect."""
        lo, hi = (np.array(b, float) for b in self.roi_of(k))
        xs = [t.trunk_row_xy[0] for t in self.plan.trees]
        x = xs[k]
        before = [v for v in xs if v < x - 1e-6]
        after = [v for v in xs if v > x + 1e-6]
        if before:
            lo[0] = max(lo[0], 0.5 * (x + max(before)))
        if after:
            hi[0] = min(hi[0], 0.5 * (x + min(after)))
        fp_row = localized.inverse()
        rlo, rhi = _box_in(fp_row, lo, hi)
        blo, bhi = _box_in(fp_row, *self.roi_of(k))
        return np.maximum(rlo, blo), np.minimum(rhi, bhi)

    def build_sim_row(self) -> None:
        from mocks.sim.row import build_sim_row

        for t in self.plan.trees:
            if not t.sim:
                from blightscout.config_loader import ConfigError

                raise ConfigError(f"tree {t.tree_id}: a simulated row needs sim = \"benchmark:N\" or \"random:SEED\" "
                                  "for every tree of the stops file")
        # the trunk of each simulated tree in its own footprint frame decides its stop, so build in two steps
        from mocks.sim.row import sim_tree

        fps = [tuple(float(v) for v in sim_tree(t.sim).trunk_xy) for t in self.plan.trees]
        entries = [(t.tree_id, t.sim, stop_pose(t.trunk_row_xy, fps[k], self.plan.side).matrix())
                   for k, t in enumerate(self.plan.trees)]
        self.sim_row = build_sim_row(entries)

    # ------------------------------------------------------------------ the run
    def run(self) -> RowResult:
        from blightscout.rundir import RunOwner

        owner = RunOwner(self.row_dir).lock()
        try:
            result = self._run(owner)
        except BaseException as e:
            owner.release(e)
            raise
        owner.release()
        return result

    def _run(self, owner: Any) -> RowResult:
        from blightscout.app import _home, _run_reporting_error, build_drivers_node, build_robot, Scene
        from blightscout.errors import StartupError
        from bus.node import Node

        self.owner = owner
        self.outputs = outputs_executor(self.cfg.run.outputs_nice)
        done = self.journal.trees()
        first = sum(1 for t in self.plan.trees if done.get(t.tree_id, {}).get("tree", {}).get("state")
                    in ("completed", "stopped"))
        (self.row_dir / "stops.toml").write_text(self.plan.to_toml())
        owner.begin(fresh=not self.resume, first_viewpoint=first, kind="row", trees=len(self.plan.trees),
                    views_per_tree=self.views, next_tree=first, simulated=self.cfg.drivers.simulated,
                    compare=str(self.compare) if self.compare else None)
        tmp = self.row_dir / ".config.toml.tmp"
        tmp.write_text(self.cfg.to_toml())
        tmp.replace(self.row_dir / "config.toml")
        if self.simulated:
            self.say(f"building the SIMULATED row: {len(self.plan.trees)} trees ...")
            self.build_sim_row()
        robot = build_robot(self.cfg, self.cfg.run.speed_scale)
        stack = contextlib.ExitStack()
        state, reason = "completed", f"all {len(self.plan.trees)} trees inspected"
        node = None
        try:
            camera_fk = None
            if self.sim_row is not None:
                from mocks.sim.row import RowCameraPose

                camera_fk = RowCameraPose(robot.robot_model)
                lo, hi = self.sim_row.scene.roi_min, self.sim_row.scene.roi_max
                scene = Scene(lo, hi, None, self.sim_row.scene, "SIMULATED row")
            else:
                scene = Scene(np.zeros(3), np.ones(3), None, None, "real row")
            drivers = build_drivers_node(self.cfg, self.cfg.bus, scene, robot.robot_model, stack, role="run",
                                         camera_fk=camera_fk)
            thread = _run_reporting_error(drivers)
            stack.callback(lambda: (drivers.stop(), thread.join(30)))
            self._warm_kernels(robot)          # while the drivers start
            if not drivers.ready.wait(90) or drivers.error:
                raise StartupError(f"the drivers node did not start: {drivers.error or 'no answer within 90 s'}")
            if drivers.base is None:
                from blightscout.config_loader import ConfigError

                raise ConfigError("[mobile_base] kind = \"none\": a row needs a mobile base (\"fake\" for the "
                                  "SIMULATED Husky, \"husky\" for a Husky A200)")
            node = Node("row", drivers.bus).open()
            stack.callback(node.close)
            if self.cfg.ros2.enabled:
                self._start_ros2(drivers, node, stack)
            self.drivers, self.node, self.camera_fk, self.motion = drivers, node, camera_fk, robot.motion
            self.stow_q = np.radians(np.asarray(self.cfg.mobile_base.stow_q_deg, float))
            self._start_segment(done)
            self.say(f"bus: {drivers.bus.hub}; base: {self.cfg.mobile_base.kind}"
                     + (" (SIMULATED Husky)" if self.cfg.mobile_base.kind == "fake" else ""))
            for k, tree in enumerate(self.plan.trees):
                rec = done.get(tree.tree_id, {})
                if rec.get("tree", {}).get("state") in ("completed", "stopped"):
                    continue
                how, why = self._tree(k, tree, rec.get("stop"))
                self._count_trees()
                if how not in ("completed", "stopped"):
                    state, reason = how, f"tree {tree.tree_id}: {why}"
                    if how == "interrupted":   # the outputs still behind draw their plots within the stop's budget
                        self.stop_event.set()
                    break
                if self.stop_event.is_set():
                    state, reason = "interrupted", "stopped by the operator"
                    break
            else:
                self._stow("end of row")
        except KeyboardInterrupt:
            state, reason = "interrupted", "stopped by the operator (Ctrl-C)"
            self.stop_event.set()
            with contextlib.suppress(Exception):
                self.drivers.base.stop()
        except Exception as e:  # noqa: BLE001 - recorded in row.json, then raised
            from blightscout.errors import error_line

            state, reason = "failed", error_line(e)[0]
            stack.close()
            with contextlib.suppress(Exception):    # the trees whose outputs are behind are committed first
                self._drain()
            self._finish(owner, state, reason)
            raise
        finally:
            stack.close()
        try:
            self._drain()
        except Exception as e:  # noqa: BLE001 - a tree's outputs failed: recorded in row.json, then raised
            from blightscout.errors import error_line

            self._finish(owner, "failed", error_line(e)[0])
            raise
        return self._finish(owner, state, reason)

    def _count_trees(self) -> None:
        """run.json next_tree: the trees committed to the row journal so far."""
        with self._commit_lock:
            self.owner.update(next_tree=sum(1 for t in self.plan.trees if self.journal.trees().get(
                t.tree_id, {}).get("tree", {}).get("state") in ("completed", "stopped")))

    def _drain(self) -> None:
        """Wait for every tree's outputs behind the robot (and its commit); the first one's error is raised."""
        futures, self.behind = self.behind, []
        try:
            for f in futures:
                f.result()
        finally:
            self.outputs.shutdown(wait=True)

    def _outputs_then_commit(self, k: int, tree: TreeStop, tree_dir: Path, seconds: dict, t0: float,
                             stop_rec: dict, pending: Any) -> None:
        """On the outputs worker: the tree's outputs (OutputsBehind.write), then its commit to the row journal."""
        from blightscout.rundir import read_status

        t = time.monotonic()
        pending.write()
        seconds["outputs_wall_s"] = time.monotonic() - t
        if read_status(tree_dir).get("loop_ended"):     # a stop cut its plots short: complete only after a resume
            self.say(f"  {tree.tree_id}: the stop left some of its plots undrawn; --resume draws them and commits it")
            return
        self._commit(k, tree, tree_dir, seconds, t0, stop_rec)
        self._count_trees()

    def _warm_kernels(self, robot: Any) -> None:
        """Compile (or load from numba's disk cache, robot_model/kernel_cache.py) the inspection's map and robot
        kernels once per row, before the first tree: a line says so, then one announced line per kernel group
        that really compiles (pipeline/warmup.py, as `inspect` prints them). Each tree's inspection, which runs
        with its own progress output off, then finds them compiled. (The SIMULATED camera's renderer is compiled
        by the row's drivers node.)"""
        from blightscout.app import _kernel_cache_dir, kernel_groups
        from pipeline.warmup import warm_groups

        self.say("kernels: loading the map's and the robot's kernels (compiled once per machine, then cached) ...")
        t0 = time.perf_counter()
        count, _ = warm_groups(kernel_groups(self.cfg, robot, None), self.say)
        how = "compiled" if count else "loaded from the cache"
        self.say(f"kernels {how} in {time.perf_counter() - t0:.0f} s ({_kernel_cache_dir()})")

    def _start_ros2(self, drivers: Any, node: Any, stack: contextlib.ExitStack) -> None:
        """--ros2: the inspect path's ROS 2 face (blightscout/ros2_face.py) on the row's bus for the whole row (the
        same topics as `inspect --ros2`, every tree's included). The drivers node's tf (forwarded to /tf) is one
        tree with the base: map -> odom (set_map_odom: the current stop's re-localization, `_set_map`) -> base_link
        (odometry) -> base_footprint -> the arm -> the cameras (drivers/node.py)."""
        from blightscout import ros2_face

        bridge, bthread = ros2_face.start(self.cfg, drivers.bus, ros2_face.urdf_text(self.cfg), announce=self.progress)
        stack.callback(ros2_face.stop, bridge, bthread)

    def _set_map(self, stop_row: Pose2) -> None:
        """The map frame of the tf tree is the inspection's (the stop's footprint, `stop_row` = row<-footprint, as
        re-localized): map<-odom from the current correction row<-odom, to the drivers node's tf."""
        mo = map_odom(stop_row, self.row_odom)
        self.drivers.set_map_odom(mo.x, mo.y, mo.yaw)

    def _view_line(self, tree: TreeStop, rec: Any) -> None:
        """One compact line per committed view of a tree's inspection: `    T01 view 2/4: 6.3 s, 3 detections`
        (seconds: the view's compute and motion phases, as timing.csv has them)."""
        seconds = sum(rec.timings_s.values()) if rec.timings_s else 0.0
        n = rec.n_detections
        self.say(f"    {tree.tree_id} view {rec.viewpoint + 1}/{self.views}: {seconds:.1f} s, {n} detection"
                 f"{'s' if n != 1 else ''}")

    def _start_segment(self, done: dict) -> None:
        """Fix this process's frames: row<-odom (belief) and, simulated, row<-odom (truth) of the fresh
        odometry frame; fresh: the robot stands at the first tree's stop; resumed: where the row journal last
        put it."""
        base = self.drivers.base
        odom = _pose_of(base.pose(timeout_s=5.0))
        start = self.stop_of(0)
        belief, truth = start, start
        stops = [r for r in self.journal.records() if r.get("event") == "stop"]
        if stops:
            belief = Pose2.from_list(stops[-1]["localized_row"])
            truth = Pose2.from_list(stops[-1].get("sim_true_row") or stops[-1]["localized_row"])
        self.row_odom = odom_correction(belief, odom)
        self._set_map(belief)
        self.sim_row_odom = None
        if self.cfg.mobile_base.kind == "fake":
            st = self.drivers.base_device.fake.control()
            self.sim_row_odom = odom_correction(truth, Pose2(st["truth"]["x"], st["truth"]["y"], st["truth"]["yaw"]))
            self._set_camera()
        self.journal.append(event="segment", overlap=self.cfg.run.overlap, row_odom=self.row_odom.as_list(),
                            sim_row_odom=None if self.sim_row_odom is None else self.sim_row_odom.as_list())

    def _true_row(self) -> Pose2 | None:
        """SIMULATED: the base's true pose in the row frame (the simulated Husky's own truth)."""
        if self.sim_row_odom is None:
            return None
        st = self.drivers.base_device.fake.control()
        return self.sim_row_odom @ Pose2(st["truth"]["x"], st["truth"]["y"], st["truth"]["yaw"])

    def _set_camera(self, pose: Pose2 | None = None) -> None:
        if self.camera_fk is not None:
            p = pose or self._true_row()
            if p is not None:
                self.camera_fk.set_base(p.x, p.y, p.yaw)

    def _stow(self, why: str) -> float:
        """The arm to the stow pose over the bus; its motion time (s). RuntimeError when refused or faulted."""
        from bus import messages as m
        from bus import topics

        from bus import convert

        q0 = np.asarray(self.drivers.arm.read_state().q, dtype=float)
        goal = m.ArmGoal(goal_id=f"stow-{why}", speed_scale=1.0)
        if np.max(np.abs(q0 - self.stow_q)) < 1e-3:
            return 0.0
        try:
            traj = self.motion.plan(q0, self.stow_q)  # the run's own planner: collision-checked, Ruckig-timed
        except Exception as e:  # noqa: BLE001 - no motion to the stow pose: hold before the base moves
            raise ArmHeld(f"no motion from {np.round(q0, 3).tolist()} to the stow pose: {e}") from e
        goal.trajectory.CopyFrom(convert.trajectory_msg(traj.t_s, traj.q, traj.qd, traj.qdd))
        r = self.node.request(topics.ARM_GOAL, goal, timeout_s=float(traj.duration_s) + 30.0)
        if not r.ok:
            name = r.fault.name if r.HasField("fault") else "refused"
            raise ArmHeld(f"arm {name} while stowing: {r.message}")
        # the interlock wants the arm still and stowed: wait until it says the base may move (bounded)
        deadline = time.monotonic() + 10.0
        while self.drivers.interlock.arm_condition() and time.monotonic() < deadline:
            time.sleep(0.05)
        return float(traj.duration_s)

    def _tree(self, k: int, tree: TreeStop, stop_rec: dict | None) -> tuple[str, str]:
        """Stop, localize, inspect and commit one tree; (how it ended, why)."""
        from blightscout.app import run_inspection
        from drivers.base import BaseFaultError, BasePose, GoalRejected

        t0 = time.monotonic()
        tree_dir = self.row_dir / "trees" / tree.tree_id
        seconds: dict[str, float] = {}
        if stop_rec is None:
            try:
                seconds["stow_s"] = self._stow(tree.tree_id)
                goal_row = self.stop_of(k)
                goal_odom = self.row_odom.inverse() @ goal_row
                start = _pose_of(self.drivers.base.pose())
                dist = start.distance_to(goal_odom)
                self.say(f"tree {k + 1}/{len(self.plan.trees)} {tree.tree_id}: driving {dist:.2f} m to x = "
                         f"{goal_row.x:.2f} m ...")
                res = self.drivers.base.drive_to(BasePose(goal_odom.x, goal_odom.y, goal_odom.yaw),
                                                 deadline_s=30.0 + 10.0 * dist)
            except (BaseFaultError, GoalRejected, ArmHeld) as e:
                return self._hold(tree, f"{e}")
            seconds["drive_s"] = float(res.duration_s)
            if not res.ok and res.fault is not None and res.fault.value != "NOT_REACHED":
                return self._hold(tree, f"base {res.fault.value}: {res.message}")
            t_loc = time.monotonic()
            odom = _pose_of(self.drivers.base.pose())
            predicted = self.row_odom @ odom
            true_row = self._true_row()
            if true_row is not None:
                from mocks.sim.row import sight_marker

                mk = self.marker_of(k)
                seen = sight_marker((true_row.x, true_row.y, true_row.yaw), (mk.x, mk.y, mk.yaw), self.rng)
                localized = localize_from_landmark(mk, Pose2(*seen))
                how = "SIMULATED trunk marker"
            else:
                localized, how = predicted, "odometry only (no marker detector on this setup yet)"
            self.row_odom = odom_correction(localized, odom)
            self._set_map(localized)
            seconds["localize_s"] = time.monotonic() - t_loc
            stop_rec = dict(event="stop", tree_id=tree.tree_id, index=k, goal_row=goal_row.as_list(),
                            odom=odom.as_list(), predicted_row=predicted.as_list(), localized_row=localized.as_list(),
                            localized_by=how, odom_error_m=predicted.distance_to(localized),
                            sim_true_row=None if true_row is None else true_row.as_list(),
                            relocalization_error_m=None if true_row is None else localized.distance_to(true_row),
                            drive_ok=bool(res.ok), drive_fault=None if res.fault is None else res.fault.value,
                            travelled_m=float(res.travelled_m), seconds=seconds)
            self.journal.append(**stop_rec)
            rel = ("" if true_row is None else f", re-localization error {stop_rec['relocalization_error_m'] * 100:.1f} cm"
                   " (SIMULATED truth)")
            self.say(f"  at x = {localized.x:.3f} m ({how}): odometry was off by {stop_rec['odom_error_m'] * 100:.1f} "
                     f"cm{rel}")
        else:
            seconds = dict(stop_rec.get("seconds") or {})
            self.say(f"tree {k + 1}/{len(self.plan.trees)} {tree.tree_id}: resuming its inspection at the stop "
                     "committed before")
        localized = Pose2.from_list(stop_rec["localized_row"])
        true_row = Pose2.from_list(stop_rec["sim_true_row"]) if stop_rec.get("sim_true_row") else None
        self._set_camera(true_row)
        scene = self._tree_scene(k, tree, localized, true_row)
        resuming = (tree_dir / "run.json").exists()
        outputs_left = False        # its views were all done, its outputs not (run_inspection: "loop_ended")
        if resuming:
            from blightscout.rundir import read_status

            status = read_status(tree_dir)
            outputs_left = bool(status.get("loop_ended"))   # also after a stop that cut its plots short
            if status.get("state") in ("completed", "stopped") and not outputs_left:
                return self._commit(k, tree, tree_dir, seconds, t0, stop_rec)
        else:
            tree_dir.mkdir(parents=True, exist_ok=True)
        region = self.own_region(k, localized) if self.gain_region == "tree" else None
        cfg = _tree_config(self.cfg, self.views, self.drivers.bus.hub, tree.tree_id, region,
                           paper_stop=self.tree_stop == "paper")
        odo, rel = stop_rec.get("odom_error_m"), stop_rec.get("relocalization_error_m")
        if outputs_left:
            self.say(f"  {tree.tree_id}: its views were done before the stop; writing its outputs")
        else:
            self.say(f"  inspecting {tree.tree_id} at its stop x = {localized.x:.2f} m, y = {localized.y:.2f} m"
                     + ("" if odo is None else f" (odometry was off by {odo * 100:.1f} cm; after re-localization "
                        + ("by odometry only" if rel is None else f"{rel * 100:.1f} cm, SIMULATED truth") + ")")
                     + f": {self.views} views" + (", resuming at its last committed view" if resuming else "")
                     + " ...")
        t_insp = time.monotonic()
        marks: dict[str, float] = {}

        def on_view(rec: Any) -> None:
            now = time.monotonic()
            marks.setdefault("first", now - sum(rec.timings_s.values()))   # when the first view began
            marks["last"] = now
            self._view_line(tree, rec)

        from blightscout.app import OutputsBehind

        result = run_inspection(cfg, tree_dir, resume_from=tree_dir if resuming else None, progress=False,
                                stop_event=self.stop_event, on_fault=self.on_fault, scene=scene, on_view=on_view,
                                outputs_behind=self.outputs_behind)
        t_end = time.monotonic()
        seconds["inspect_wall_s"] = seconds.get("inspect_wall_s", 0.0) + t_end - t_insp
        if marks:
            # wall seconds of the tree's inspection before its first view (set-up: config, map, planner, the
            # drivers' attach) and after its last (the tree's outputs: map, symptoms, plots, report.html, when
            # not behind); not in robot_s (module docstring of pipeline/overlap.py; docs/experiments.md)
            seconds["setup_wall_s"] = max(marks["first"] - t_insp, 0.0)
            seconds["outputs_wall_s"] = t_end - marks["last"]
        if isinstance(result, OutputsBehind):       # the loop ended by itself: the robot goes on (module docstring)
            self.behind.append(self.outputs.submit(self._outputs_then_commit, k, tree, tree_dir, seconds, t0,
                                                   stop_rec, result))
            return result.state, result.reason
        if result.state not in ("completed", "stopped"):
            self.journal.append(event="tree", tree_id=tree.tree_id, state=result.state, reason=result.reason,
                                views=result.views)
            return result.state, result.reason
        return self._commit(k, tree, tree_dir, seconds, t0, stop_rec)

    def _tree_scene(self, k: int, tree: TreeStop, localized: Pose2, true_row: Pose2 | None) -> Any:
        """The tree's inspection scene in the footprint frame of its stop: the box from the re-localized pose;
        SIMULATED ground truth: every marker of the row inside that box, moved with the TRUE pose (the map is
        built from the arm's kinematics in the true footprint frame)."""
        from blightscout.app import Scene
        from calib.ground_truth import GroundTruth, GTMarker
        from mocks.sim.row import ID_STRIDE

        fp_row = localized.inverse()
        lo_r, hi_r = self.roi_of(k)
        lo, hi = _box_in(fp_row, lo_r, hi_r)
        trunk = fp_row.apply(np.array(tree.trunk_row_xy))
        gt = None
        if self.sim_row is not None and true_row is not None:
            fp_true = true_row.inverse()
            markers = []
            for t in self.sim_row.trees:
                for mid, cid, p in t.markers_row:
                    q = fp_true.apply(p)
                    if np.all(q >= lo) and np.all(q <= hi):
                        markers.append(GTMarker(ID_STRIDE * (t.index + 1) + mid, cid, q))
            gt = GroundTruth("base_footprint", tuple(markers))
        desc = (f"tree {tree.tree_id} of the row (x = {tree.x_m:.2f} m)"
                + (f", SIMULATED {tree.sim.replace(':', ' ')} with its neighbours" if tree.sim else ""))
        return Scene(lo, hi, gt, SimpleNamespace(trunk_xy=np.asarray(trunk[:2])), desc)

    def _commit(self, k: int, tree: TreeStop, tree_dir: Path, seconds: dict, t0: float, stop_rec: dict) -> tuple[str, str]:
        from blightscout.rundir import read_status

        status = read_status(tree_dir)
        phases = _timing_sums(tree_dir / "timing.csv")
        hidden = phases.pop("hidden", 0.0)
        seconds.update({f"{p}_s": v for p, v in phases.items()})
        # robot time counts the compute the arm's motion did not hide ([run] overlap, pipeline/overlap.py)
        seconds["compute_total_s"] = sum(phases.values())
        seconds["hidden_s"] = hidden
        seconds["compute_s"] = seconds["compute_total_s"] - hidden
        seconds["motion_s"] = _planned_motion_s(tree_dir / "views.jsonl")
        robot_s = (seconds.get("stow_s", 0.0) + seconds.get("drive_s", 0.0) + seconds.get("localize_s", 0.0)
                   + seconds["compute_s"] + seconds["motion_s"])
        seconds["robot_s"] = robot_s
        seconds["wall_s"] = seconds.get("wall_s", 0.0) + time.monotonic() - t0
        views = int(status.get("next_viewpoint", 0))
        self.journal.append(event="tree", tree_id=tree.tree_id, state=status.get("state"), reason=status.get("reason"),
                            stopped_by=status.get("stopped_by") or "", views=views, symptoms=status.get("symptoms"),
                            tree_map_f1=status.get("mean_f1"), seconds=seconds)
        why = {"information": " (more views added little)", "time_budget": " (time budget)"}.get(
            status.get("stopped_by") or "", "")
        self.say(f"  {tree.tree_id}: {views} views{why}, {status.get('symptoms', 0)} symptoms, {robot_s:.0f} s robot time"
                 + ("" if status.get("mean_f1") is None else f", tree map F1 {status['mean_f1']:.2f} (SIMULATED)")
                 + f" -> {tree_dir / 'report.html'}")
        return "completed", ""

    def _hold(self, tree: TreeStop, why: str) -> tuple[str, str]:
        """A base or arm fault before the tree's inspection: stop the base, hold, and end the row resumably."""
        with contextlib.suppress(Exception):
            self.drivers.base.stop()
        self.say(f"  {tree.tree_id}: {why}; the base and the arm hold. Resume with --resume once it is cleared.")
        self.journal.append(event="hold", tree_id=tree.tree_id, reason=why)
        return "fault", why

    def _finish(self, owner: Any, state: str, reason: str) -> RowResult:
        from pipeline.row.outputs import write_row_outputs

        from pipeline.row.rowmap import RowMarker

        markers = None if self.sim_row is None else [
            RowMarker(t.tree_id, int(mid), int(cid), tuple(float(v) for v in p))
            for t in self.sim_row.trees for mid, cid, p in t.markers_row]
        summary = write_row_outputs(self.row_dir, self.plan, self.journal.records(), markers, self.compare,
                                    simulated=self.cfg.drivers.simulated, state=state, reason=reason,
                                    radius_m=self.cfg.evaluation.radius_m)
        owner.end(state, reason, next_tree=summary["trees_done"], next_viewpoint=summary["trees_done"],
                  symptoms=summary["symptoms"], trees_per_hour=summary["trees_per_hour"],
                  changes=summary.get("changes"))
        return RowResult(state, reason, self.row_dir, summary["trees_done"], len(self.plan.trees),
                         summary["symptoms"], summary["trees_per_hour"], summary.get("changes"))


class ArmHeld(RuntimeError):
    """The arm refused or faulted on its way to the stow pose: the row holds before driving."""


def _timing_sums(path: Path) -> dict[str, float]:
    """Seconds per compute phase summed over a tree run's timing.csv (every `<phase>_s` column but the arm's
    motion, which the simulated arm executes faster than real time, and the total); "hidden": the compute
    hidden behind the arm's motion (one view behind), part of the phases' sums."""
    import csv

    out: dict[str, float] = {}
    if not path.exists():
        return out
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            for k, v in r.items():
                if k and k.endswith("_s") and k not in ("total_s", "motion_s") and v not in (None, ""):
                    out[k[:-2]] = out.get(k[:-2], 0.0) + float(v)
    return out


def _planned_motion_s(views_jsonl: Path) -> float:
    """The arm's motion time of a tree run: its motion clock (the sum of the planned trajectories' durations,
    at the arm's real limits) at the last committed view (views.jsonl elapsed_s)."""
    last = 0.0
    if views_jsonl.exists():
        for line in views_jsonl.read_text().splitlines():
            try:
                last = float(json.loads(line).get("elapsed_s", last))
            except (json.JSONDecodeError, TypeError, ValueError):
                break
    return last


def run_row(cfg: AppConfig, row_dir: Path, plan: RowPlan, views: int, resume: bool = False,
            compare: Path | None = None, progress: bool = True, stop_event: threading.Event | None = None,
            on_fault: Any = None, seed: int = 0) -> RowResult:
    """Run (or resume) the row `plan` into `row_dir` (module docstring)."""
    return RowRun(cfg, row_dir, plan, views, resume, compare, progress, stop_event, on_fault, seed).run()


__all__ = ["DEFAULT_SPACING_M", "RowJournal", "RowResult", "default_plan", "run_row"]
