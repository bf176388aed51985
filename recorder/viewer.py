"""The Rerun viewer: bus messages (live, or from a recording) -> an explicit `rr.RecordingStream` with a sink.

Entity paths (world = the robot's base footprint, z up):
    world/robot/arm/<link>                 Transform3D per URDF link from the joint states, primitive visuals
    world/robot/camera/left|right          Transform3D (camera optical frame; URDF FK at the capture's joint
                                           state, or the TF topic) + Pinhole (K of the calibration, RDF)
    world/robot/camera/left|right/image    EncodedImage (cv2 JPEG)
    world/robot/camera/left/detections     Boxes2D of the symptom detections (scaled to the raw image)
    world/robot/camera/left/depth          DepthImage (simulated captures carry ground-truth depth)
    world/perception/cloud                 Points3D, colored by class
    world/map/voxels                       Boxes3D, colored by class, shaded by confidence (dark = unsure)
    world/map/clusters                     Points3D + labels of symptom clusters
    world/plan/candidates, world/plan/chosen  Arrows3D along each candidate's optical axis (chosen: thick, yellow)
    metrics/f1/<class>, metrics/coverage_percent, metrics/mean_f1, timing/<phase>_s   Scalars
    log                                    TextLog
Timelines: `time` (message log time, ns) and `viewpoint` (from the pipeline's messages).

Messages are dispatched by their protobuf type name and decoded with the schema stored beside them (MCAP) or
the bus codec (live), so the viewer depends on nothing but the message contract. Never `rr.spawn()` on a
headless box (DATAPLANE §3.3): sinks are a file (`--save`), and/or the standalone `rerun --serve-web` process
bound to 127.0.0.1 (`--web`; the SDK's own servers bind 0.0.0.0).
"""
from __future__ import annotations

import argparse
import errno
import logging
import os
import signal
import subprocess
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from bus.convert import CLASS_RGB
from bus.stereo import StereoAssembler
from recorder.mcap_reader import iter_recording, read_attachments, recording_files
from recorder.pb_schema import decode
from recorder.urdf_chain import UrdfChain, parse_urdf

log = logging.getLogger(__name__)

CLASS_NAMES = {0: "shepherd's crook", 1: "canker", -1: "background", -2: "unset"}
CLASS_COLORS = CLASS_RGB
LEFT_FRAME, RIGHT_FRAME = "camera_left_optical_frame", "camera_right_optical_frame"
# the map's point cloud (for other tools) repeats map/voxels, which the viewer draws as boxes
_DRAWN_OTHERWISE = ("pipeline/map/cloud",)


def class_colors(class_ids: np.ndarray, confidences: np.ndarray | None = None) -> np.ndarray:
    """RGB uint8 per element: the class color, scaled by 0.25 + 0.75 * confidence (dark = unsure)."""
    cids = np.asarray(class_ids).astype(np.int64)
    out = np.full((len(cids), 3), 128, np.float32)
    for c, rgb in CLASS_COLORS.items():
        out[cids == c] = rgb
    if confidences is not None:
        out *= (0.25 + 0.75 * np.clip(np.asarray(confidences, np.float32), 0, 1))[:, None]
    return out.astype(np.uint8)


def mat_to_quat_xyzw(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of a rotation matrix (Shepperd's method)."""
    m = np.asarray(R, float)
    t = np.trace(m)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
    else:
        i = int(np.argmax(np.diag(m)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + m[i, i] - m[j, j] - m[k, k])
        q = [0.0, 0.0, 0.0, (m[k, j] - m[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (m[j, i] + m[i, j]) / s
        q[k] = (m[k, i] + m[i, k]) / s
    q = np.asarray(q)
    return q / np.linalg.norm(q)


def quat_to_mat(x: float, y: float, z: float, w: float) -> np.ndarray:
    n = np.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def raw_image_array(img) -> np.ndarray:
    """HxWx3 RGB (or HxW mono) uint8 view of a foxglove.RawImage (rgb8/bgr8/mono8)."""
    ch = 1 if img.encoding == "mono8" else 3
    step = img.step or img.width * ch
    a = np.frombuffer(img.data, np.uint8)[: step * img.height].reshape(img.height, step)[:, : img.width * ch]
    a = a.reshape(img.height, img.width, ch) if ch == 3 else a.reshape(img.height, img.width)
    return a[:, :, ::-1] if img.encoding == "bgr8" else a


_PACKED_TYPES = {1: np.uint8, 2: np.int8, 3: np.uint16, 4: np.int16, 5: np.uint32, 6: np.int32, 7: np.float32,
                 8: np.float64}


def point_cloud_fields(pc) -> dict[str, np.ndarray]:
    """foxglove.PointCloud -> field name -> (N,) array (packed little-endian fields at their offsets)."""
    n = len(pc.data) // pc.point_stride if pc.point_stride else 0
    buf = np.frombuffer(pc.data, np.uint8)[: n * pc.point_stride].reshape(n, pc.point_stride)
    out = {}
    for f in pc.fields:
        dt = np.dtype(_PACKED_TYPES.get(f.type, np.float32)).newbyteorder("<")
        out[f.name] = buf[:, f.offset:f.offset + dt.itemsize].copy().view(dt).reshape(n)
    return out


@dataclass
class ViewerOptions:
    """What the viewer draws and how.

    jpeg_quality: quality of the cv2 JPEG the camera images are logged as (raw frames make huge .rrd files).
    image_plane_distance_m: how far in front of the camera the image plane/frustum is drawn.
    max_voxels: draw at most this many voxels (the highest-confidence ones first).
    log_depth: log simulated ground-truth depth images when a capture carries them.
    arm_every_n: log every n-th joint state (100 Hz joint states are more than a viewer needs).
    """

    jpeg_quality: int = 85
    image_plane_distance_m: float = 0.25
    max_voxels: int = 200_000
    log_depth: bool = True
    arm_every_n: int = 5

    def __post_init__(self) -> None:
        if not 1 <= self.jpeg_quality <= 100:
            raise ValueError(f"jpeg_quality: must be in [1, 100], got {self.jpeg_quality}")
        if self.image_plane_distance_m <= 0:
            raise ValueError(f"image_plane_distance_m: must be > 0, got {self.image_plane_distance_m}")
        if self.max_voxels < 1 or self.arm_every_n < 1:
            raise ValueError("max_voxels and arm_every_n: must be >= 1")


class BlightscoutViewer:
    """Logs decoded bus messages into `rec` (an `rr.RecordingStream` that already has a sink)."""

    def __init__(self, rec, urdf_text: str | None = None, options: ViewerOptions | None = None):
        import rerun as rr

        self.rr = rr
        self.rec = rec
        self.options = options or ViewerOptions()
        self.chain: UrdfChain | None = parse_urdf(urdf_text) if urdf_text else None
        self.logged: Counter = Counter()      # type name -> messages logged
        self.viewpoint: int | None = None
        self._joint_count = 0
        self._tf: dict[str, tuple[str, np.ndarray]] = {}   # child frame -> (parent frame, T_parent_child)
        self._calib: dict[str, object] = {}                 # "left"/"right" -> CameraCalibration
        self._raw_size: tuple[int, int] | None = None       # (w, h) of the last left image
        self._captures = StereoAssembler()                  # pairing + per-camera images -> one capture
        self._log_static()
        self._handlers = {
            "blightscout.StereoCapture": self.log_capture_part, "blightscout.JointState": self.log_joint_state,
            "blightscout.Detections": self.log_detections, "blightscout.VoxelList": self.log_voxels,
            "blightscout.MapSummary": self.log_map_summary, "blightscout.ViewpointPlan": self.log_plan,
            "blightscout.Metrics": self.log_metrics, "foxglove.CameraCalibration": self.log_calibration,
            "foxglove.FrameTransforms": self.log_tf, "foxglove.PointCloud": self.log_cloud,
            "foxglove.RawImage": self.log_capture_part, "foxglove.CompressedImage": self.log_capture_part,
            "foxglove.Log": self.log_text, "blightscout.ArmFault": self.log_fault,
        }

    # -- dispatch ------------------------------------------------------------------------------------------------
    def handle(self, topic: str, type_name: str, msg, stamp_ns: int) -> bool:
        """Log one decoded message; False when its type is not drawn."""
        fn = self._handlers.get(type_name)
        if fn is None or topic.endswith(_DRAWN_OTHERWISE):
            return False
        self.rec.set_time("time", timestamp=np.datetime64(int(stamp_ns), "ns"))
        if self.viewpoint is not None:
            self.rec.set_time("viewpoint", sequence=self.viewpoint)
        fn(msg)
        self.logged[type_name] += 1
        return True

    # -- static --------------------------------------------------------------------------------------------------
    def _log_static(self) -> None:
        rr, rec = self.rr, self.rec
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        # detection masks: label = class_id + 1
        rec.log("world/robot/camera/left/image/masks", rr.AnnotationContext(
            [(c + 1, CLASS_NAMES[c], CLASS_COLORS[c]) for c in (0, 1)]), static=True)
        if self.chain is None:
            return
        for link, visuals in self.chain.visuals.items():
            for i, v in enumerate(visuals):
                path = f"world/robot/arm/{link}/visual_{i}"
                R, t = v.T_link_visual[:3, :3], v.T_link_visual[:3, 3]
                q = rr.Quaternion(xyzw=mat_to_quat_xyzw(R))
                color = (180, 180, 190) if link.startswith("link") else (110, 110, 120)
                if v.kind == "box":
                    rec.log(path, rr.Boxes3D(centers=[t], half_sizes=[np.array(v.size) / 2], quaternions=[q],
                                             colors=[color], fill_mode="solid"), static=True)
                elif v.kind == "cylinder":
                    rec.log(path, rr.Cylinders3D(centers=[t], radii=[v.size[0]], lengths=[v.size[1]],
                                                 quaternions=[q], colors=[color], fill_mode="solid"), static=True)
                elif v.kind == "sphere":
                    rec.log(path, rr.Ellipsoids3D(centers=[t], half_sizes=[[v.size[0]] * 3], colors=[color],
                                                  fill_mode="solid"), static=True)
        self._log_arm({})

    # -- arm and cameras -----------------------------------------------------------------------------------------
    def _log_arm(self, q: dict[str, float]) -> dict[str, np.ndarray]:
        poses = self.chain.link_poses(q)
        for link, T in poses.items():
            self.rec.log(f"world/robot/arm/{link}",
                         self.rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        return poses

    def log_joint_state(self, js) -> None:
        self._joint_count += 1
        if self.chain is None or (self._joint_count - 1) % self.options.arm_every_n:
            return
        self._log_arm(dict(zip(js.names, js.position)) if js.names else
                      dict(zip(self.chain.movable_joints, js.position)))

    def _camera_pose(self, frame_id: str, js=None) -> np.ndarray | None:
        """T_world_frame: URDF forward kinematics at the capture's joint state, else the tf tree. A frame whose
        recorded static transform hangs off another camera (right from left: the stereo calibration) is placed
        from that camera, not from the URDF's nominal mount."""
        parent = self._tf.get(frame_id, (None,))[0]
        if parent in (LEFT_FRAME, RIGHT_FRAME) and parent != frame_id:
            T_parent = self._camera_pose(parent, js)
            if T_parent is not None:
                return T_parent @ self._tf[frame_id][1]
        if self.chain is not None and js is not None and len(js.position):
            q = dict(zip(js.names, js.position)) if js.names else dict(zip(self.chain.movable_joints, js.position))
            poses = self.chain.link_poses(q)
            if frame_id in poses:
                return poses[frame_id]
        T, f, seen = np.eye(4), frame_id, set()
        if f not in self._tf:
            return None
        while f in self._tf and f not in seen:
            seen.add(f)
            parent, Tpc = self._tf[f]
            T = Tpc @ T
            f = parent
        return T

    def _log_camera(self, side: str, img, js, stamp_ns: int) -> None:
        rr, rec = self.rr, self.rec
        base = f"world/robot/camera/{side}"
        frame = img.frame_id or (LEFT_FRAME if side == "left" else RIGHT_FRAME)
        T = self._camera_pose(frame, js)
        if T is None and frame != (LEFT_FRAME if side == "left" else RIGHT_FRAME):
            T = self._camera_pose(LEFT_FRAME if side == "left" else RIGHT_FRAME, js)
        if T is not None:
            rec.log(base, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        cal = self._calib.get(side)
        if not img.width and cal is not None:   # a JPEG image: its size is the calibration's
            img.width, img.height = cal.width, cal.height
        if cal is not None and len(cal.K) == 9:
            K = np.asarray(cal.K, float).reshape(3, 3)
            sx, sy = img.width / max(cal.width, 1), img.height / max(cal.height, 1)
            K = np.diag([sx, sy, 1.0]) @ K
        else:   # no calibration yet: a 60 degree horizontal field of view placeholder
            f = img.width / (2 * np.tan(np.radians(30)))
            K = np.array([[f, 0, img.width / 2], [0, f, img.height / 2], [0, 0, 1]])
        rec.log(base, rr.Pinhole(image_from_camera=K, width=img.width, height=img.height,
                                 camera_xyz=rr.ViewCoordinates.RDF,
                                 image_plane_distance=self.options.image_plane_distance_m))
        self._log_pixels(f"{base}/image", img)

    def _log_pixels(self, path: str, img) -> None:
        rr = self.rr
        if hasattr(img, "format"):   # CompressedImage
            fmt = img.format.lower()
            media = {"jpeg": "image/jpeg", "jpg": "image/jpeg", "png": "image/png"}.get(fmt)
            if media:
                self.rec.log(path, rr.EncodedImage(contents=img.data, media_type=media))
            return
        if img.encoding == "jpeg":   # nested RawImage re-encoded by the recorder (recorder.jpeg_reencode)
            self.rec.log(path, rr.EncodedImage(contents=img.data, media_type="image/jpeg"))
            return
        if img.encoding not in ("rgb8", "bgr8", "mono8"):
            return
        a = raw_image_array(img)
        bgr = cv2.cvtColor(a, cv2.COLOR_RGB2BGR) if a.ndim == 3 else a
        ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(bgr), [cv2.IMWRITE_JPEG_QUALITY,
                                                                   self.options.jpeg_quality])
        if ok:
            self.rec.log(path, rr.EncodedImage(contents=buf.tobytes(), media_type="image/jpeg"))

    def log_stereo(self, cap) -> None:
        js = cap.joint_state if cap.HasField("joint_state") else None
        if cap.HasField("left"):
            self._log_camera("left", cap.left, js, cap.left_stamp_ns)
            self._raw_size = (cap.left.width, cap.left.height)
        if cap.HasField("right"):
            self._log_camera("right", cap.right, js, cap.right_stamp_ns)
        st = cap.sim_truth if cap.HasField("sim_truth") else None
        if self.options.log_depth and st is not None and st.depth and st.width and st.height:
            depth = np.frombuffer(st.depth, "<f4")[: st.width * st.height].reshape(st.height, st.width)
            self.rec.log("world/robot/camera/left/depth", self.rr.DepthImage(depth, meter=1.0))

    def log_capture_part(self, msg) -> None:
        """A pairing or a camera image: the capture is drawn once its pairing and both images are here."""
        full = self._captures.add(type(msg).DESCRIPTOR.full_name, msg)
        if full is not None:
            self.log_stereo(full)

    def log_calibration(self, cal) -> None:
        side = "right" if "right" in (cal.frame_id or "") else "left"
        self._calib[side] = cal

    def log_tf(self, tfs) -> None:
        for t in tfs.transforms:
            T = np.eye(4)
            T[:3, :3] = quat_to_mat(t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w) \
                if t.HasField("rotation") else np.eye(3)
            T[:3, 3] = [t.translation.x, t.translation.y, t.translation.z]
            self._tf[t.child_frame_id] = (t.parent_frame_id, T)

    # -- perception, map, planning, evaluation -------------------------------------------------------------------
    def log_detections(self, det) -> None:
        rr = self.rr
        w, h = det.image_width or 1, det.image_height or 1
        sx, sy = (self._raw_size[0] / w, self._raw_size[1] / h) if self._raw_size else (1.0, 1.0)
        mins, sizes, colors, labels = [], [], [], []
        for d in det.detections:
            mins.append([d.x1 * sx, d.y1 * sy])
            sizes.append([(d.x2 - d.x1) * sx, (d.y2 - d.y1) * sy])
            colors.append(CLASS_COLORS.get(d.class_id, (255, 255, 255)))
            labels.append(f"{d.class_name or CLASS_NAMES.get(d.class_id, d.class_id)} {d.score:.2f}")
        self.rec.log("world/robot/camera/left/image/detections",
                     rr.Boxes2D(mins=np.reshape(mins, (-1, 2)), sizes=np.reshape(sizes, (-1, 2)),
                                colors=colors or None, labels=labels or None))
        masked = [d for d in det.detections if d.mask and d.mask_width and d.mask_height]
        if masked:
            W, H = self._raw_size or (w, h)
            labels_img = np.zeros((H, W), np.uint8)          # 0 none, class_id + 1 inside a mask
            for d in masked:
                x1, y1 = int(round(d.x1 * sx)), int(round(d.y1 * sy))
                x2, y2 = min(int(round(d.x2 * sx)), W), min(int(round(d.y2 * sy)), H)
                if x2 <= x1 or y2 <= y1 or x1 < 0 or y1 < 0:
                    continue
                m = np.frombuffer(d.mask, np.uint8)[: d.mask_width * d.mask_height]
                m = m.reshape(d.mask_height, d.mask_width)
                m = cv2.resize(m, (x2 - x1, y2 - y1), interpolation=cv2.INTER_NEAREST)
                labels_img[y1:y2, x1:x2][m > 0] = d.class_id + 1
            self.rec.log("world/robot/camera/left/image/masks", rr.SegmentationImage(labels_img, opacity=0.5))

    def log_voxels(self, vl) -> None:
        centers = np.frombuffer(vl.centers, "<f4").reshape(-1, 3)
        cids = np.frombuffer(vl.class_ids, np.int8)[: len(centers)]
        conf = np.frombuffer(vl.confidences, "<f4")[: len(centers)]
        if len(conf) != len(centers):
            conf = np.ones(len(centers), np.float32)
        if len(cids) != len(centers):
            cids = np.full(len(centers), -2, np.int8)
        if len(centers) > self.options.max_voxels:
            keep = np.argsort(-conf)[: self.options.max_voxels]
            centers, cids, conf = centers[keep], cids[keep], conf[keep]
        half = (vl.resolution_m or 0.01) / 2
        self.rec.log("world/map/voxels", self.rr.Boxes3D(
            centers=centers, half_sizes=np.full((len(centers), 3), half, np.float32),
            colors=class_colors(cids, conf), fill_mode="solid"))

    def log_map_summary(self, ms) -> None:
        rr = self.rr
        self.viewpoint = int(ms.viewpoint)
        self.rec.set_time("viewpoint", sequence=self.viewpoint)
        if ms.HasField("roi_min") and ms.HasField("roi_max"):
            lo = np.array([ms.roi_min.x, ms.roi_min.y, ms.roi_min.z])
            hi = np.array([ms.roi_max.x, ms.roi_max.y, ms.roi_max.z])
            self.rec.log("world/map/roi", rr.Boxes3D(mins=[lo], sizes=[hi - lo], colors=[(80, 120, 255)]),
                         static=True)
        pts = np.array([[c.centroid.x, c.centroid.y, c.centroid.z] for c in ms.clusters]).reshape(-1, 3)
        cids = np.array([c.class_id for c in ms.clusters], np.int64)
        labels = [f"{CLASS_NAMES.get(c.class_id, c.class_id)} ({c.voxel_count} vx, {c.mean_confidence:.2f})"
                  for c in ms.clusters]
        self.rec.log("world/map/clusters", rr.Points3D(pts, colors=class_colors(cids), radii=0.02,
                                                       labels=labels or None))
        self.rec.log("metrics/coverage", rr.Scalars(float(ms.coverage)))

    def log_plan(self, plan) -> None:
        rr = self.rr
        self.viewpoint = int(plan.viewpoint)
        self.rec.set_time("viewpoint", sequence=self.viewpoint)

        def ray(pose, length=0.15):
            p = np.array([pose.position.x, pose.position.y, pose.position.z])
            R = quat_to_mat(pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w)
            return p, R[:, 2] * length   # optical axis = camera z

        origins, vectors, colors = [], [], []
        utils = np.array([c.utility for c in plan.candidates], float)
        umax = float(utils.max()) if len(utils) and utils.max() > 0 else 1.0
        for c in plan.candidates:
            o, v = ray(c.pose)
            origins.append(o)
            vectors.append(v)
            s = max(c.utility, 0.0) / umax
            colors.append((int(60 + 195 * s), int(60 + 100 * s), 200) if c.feasible else (90, 90, 90))
        self.rec.log("world/plan/candidates", rr.Arrows3D(origins=np.reshape(origins, (-1, 3)),
                                                          vectors=np.reshape(vectors, (-1, 3)),
                                                          colors=colors or None, radii=0.002))
        if plan.HasField("pose") and not plan.stop:
            o, v = ray(plan.pose, 0.25)
            self.rec.log("world/plan/chosen", rr.Arrows3D(origins=[o], vectors=[v], colors=[(255, 220, 0)],
                                                          radii=0.006, labels=[f"view {plan.viewpoint}"]))
        self.rec.log("timing/planning_s", rr.Scalars(float(plan.planning_time_s)))
        if plan.stop:
            self.rec.log("log", rr.TextLog(f"planner stopped: {plan.reason}", level="INFO"))

    def log_metrics(self, m) -> None:
        rr = self.rr
        self.viewpoint = int(m.viewpoint)
        self.rec.set_time("viewpoint", sequence=self.viewpoint)
        self.rec.log("metrics/coverage_percent", rr.Scalars(float(m.coverage_percent)))
        self.rec.log("metrics/mean_f1", rr.Scalars(float(m.mean_f1)))
        for c in m.classes:
            name = CLASS_NAMES.get(c.class_id, str(c.class_id)).replace("'", "").replace(" ", "_")
            self.rec.log(f"metrics/f1/{name}", rr.Scalars(float(c.f1)))
        for t in m.timings:
            self.rec.log(f"timing/{t.phase}_s", rr.Scalars(float(t.seconds)))

    def log_cloud(self, pc) -> None:
        f = point_cloud_fields(pc)
        if not {"x", "y", "z"} <= set(f):
            return
        pts = np.stack([f["x"], f["y"], f["z"]], axis=1).astype(np.float32)
        cids = f.get("class_id", np.full(len(pts), -2))
        conf = f.get("confidence")
        self.rec.log("world/perception/cloud", self.rr.Points3D(pts, colors=class_colors(cids, conf), radii=0.003))

    def log_text(self, lg) -> None:
        level = {1: "DEBUG", 2: "INFO", 3: "WARN", 4: "ERROR", 5: "CRITICAL"}.get(int(lg.level), "INFO")
        self.rec.log("log", self.rr.TextLog(f"{lg.name}: {lg.message}" if lg.name else lg.message, level=level))

    def log_fault(self, f) -> None:
        self.rec.log("log", self.rr.TextLog(f"arm fault {f.name} ({f.code}): {f.message}", level="ERROR"))


def default_blueprint():
    """The layout: the 3D world; the left/right camera images; metrics, timings and the log."""
    import rerun.blueprint as rrb
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="world", name="world"),
            rrb.Vertical(rrb.Spatial2DView(origin="world/robot/camera/left", name="left camera"),
                         rrb.Spatial2DView(origin="world/robot/camera/right", name="right camera")),
            rrb.Vertical(rrb.TimeSeriesView(origin="metrics", name="F1 / coverage"),
                         rrb.TimeSeriesView(origin="timing", name="timings (s)"),
                         rrb.TextLogView(origin="log", name="log")),
            column_shares=[3, 2, 2]),
        collapse_panels=True)


def new_recording(application_id: str = "blightscout", recording_id: str | None = None):
    """An explicit RecordingStream (no global state). Send `default_blueprint()` once a sink is set."""
    import rerun as rr
    return rr.RecordingStream(application_id, recording_id=recording_id)


def urdf_from_recording(path: str | os.PathLike) -> str | None:
    """The first `*.urdf` attachment of a recording (the run stores the robot description), or None."""
    for f in recording_files(path):
        try:
            for name, (_, data) in read_attachments(f).items():
                if name.endswith(".urdf"):
                    return data.decode()
        except Exception:  # noqa: BLE001 - no attachments or an unreadable file: no URDF
            return None
    return None


def log_recording(viewer: BlightscoutViewer, path: str | os.PathLike, start_ns: int | None = None,
                  end_ns: int | None = None) -> Counter:
    """Log every drawable message of an MCAP recording (decoded with the schema stored in the file)."""
    for m in iter_recording(path, start_ns=start_ns, end_ns=end_ns):
        if m.schema_encoding != "protobuf" or m.schema_name not in viewer._handlers:
            continue
        try:
            msg = decode(m.schema_name, m.schema_data, m.data)
        except Exception as e:  # noqa: BLE001 - one bad message must not stop the conversion
            log.warning("%s at %d: cannot decode %s: %s", m.topic, m.log_time_ns, m.schema_name, e)
            continue
        viewer.handle(m.topic, m.schema_name, msg, m.log_time_ns)
    return viewer.logged


def mcap_to_rrd(mcap_path: str | os.PathLike, rrd_path: str | os.PathLike, urdf_text: str | None = None,
                options: ViewerOptions | None = None) -> Counter:
    """Convert a recording into a Rerun .rrd by decoding our messages; returns messages logged per type.

    The URDF defaults to the recording's `*.urdf` attachment (if any)."""
    rec = new_recording()                  # a fresh random recording id; the name says where it came from
    partial = partial_path(rrd_path)
    rec.save(str(partial), default_blueprint=default_blueprint())
    rec.send_recording_name(Path(mcap_path).stem)
    done = False
    try:
        viewer = BlightscoutViewer(rec, urdf_text if urdf_text is not None else urdf_from_recording(mcap_path),
                                   options)
        counts = log_recording(viewer, mcap_path)
        done = True
        return counts
    finally:
        rec.flush()
        rec.disconnect()
        _finish_partial(partial, rrd_path, done)


def partial_path(path: str | os.PathLike) -> Path:
    """Where an output file is written until it is complete (then renamed to `path`): a failed or killed
    conversion never leaves a file under the final name that looks complete."""
    p = Path(path)
    return p.with_name(f".{p.stem}.partial{p.suffix}")


def _finish_partial(partial: Path, path: str | os.PathLike, ok: bool) -> None:
    if ok:
        partial.replace(path)
    else:
        partial.unlink(missing_ok=True)


def rerun_mcap_convert(mcap_path: str | os.PathLike, rrd_path: str | os.PathLike, timeout_s: float = 120) -> None:
    """Rerun's own MCAP loader (`rerun mcap convert IN -o OUT`), with the binary from the installed wheel."""
    subprocess.run([str(rerun_binary()), "mcap", "convert", str(mcap_path), "-o", str(rrd_path)], check=True,
                   capture_output=True, timeout=timeout_s, env={**os.environ, "RERUN_ANALYTICS": "0"})


def rerun_binary() -> Path:
    """The real viewer binary of the installed rerun wheel (not the Python shim: killing it orphans the viewer)."""
    import rerun_cli
    p = Path(rerun_cli.__file__).resolve().parent / "rerun"
    if not p.exists():
        raise FileNotFoundError(f"rerun viewer binary not found at {p}")
    return p


class WebViewerServer:
    """The standalone `rerun --serve-web` process bound to 127.0.0.1 (own process group, stopped by close())."""

    def __init__(self, grpc_port: int = 9876, web_port: int = 9090, memory_limit: str = "2GB"):
        self.grpc_url = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
        self.web_url = f"http://127.0.0.1:{web_port}/?url={self.grpc_url}"
        self.proc = subprocess.Popen(
            [str(rerun_binary()), "--serve-web", "--bind", "127.0.0.1", "--port", str(grpc_port),
             "--web-viewer-port", str(web_port), "--server-memory-limit", memory_limit],
            start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            env={**os.environ, "RERUN_ANALYTICS": "0"})
        time.sleep(1.0)
        if self.proc.poll() is not None:
            raise RuntimeError(f"rerun --serve-web exited at once (code {self.proc.returncode}); is port "
                               f"{grpc_port} or {web_port} in use?")

    def close(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=5)


def view_live(viewer: BlightscoutViewer, bus, duration_s: float | None = None,
              stop_event: threading.Event | None = None, queue_max_mb: float = 128.0) -> Counter:
    """Log the live bus until stopped (or `duration_s`): one subscription per stream topic (camera topics keep
    only the newest frame), a bounded hand-off queue so a slow viewer drops frames instead of stalling the bus."""
    from bus import codec, topics
    from bus.node import Node
    from recorder.recorder_node import _ByteQueue

    stop = stop_event or threading.Event()
    q = _ByteQueue(int(queue_max_mb * 1e6))
    dropped: Counter = Counter()

    def on_sample(key: str, payload: bytes, type_name: str, stamp_ns: int) -> None:
        if not q.put((key, payload, type_name, stamp_ns)):
            dropped[key] += 1

    node = Node("viewer", bus, role="auto")   # first on the host: it is the hub the others find
    try:
        for t in topics.ALL:
            if not t.is_query:
                node.subscribe_raw(t.key(bus.robot), on_sample, newest_only=t.newest_only)
        t_end = None if duration_s is None else time.monotonic() + duration_s
        while not stop.is_set() and (t_end is None or time.monotonic() < t_end):
            item = q.get(timeout=0.1)
            if item is None:
                continue
            key, payload, type_name, stamp_ns = item
            try:
                viewer.handle(key, type_name, codec.decode(type_name, payload), stamp_ns)
            except codec.CodecError as e:
                log.warning("%s: %s", key, e)
    finally:
        node.close()
    if dropped:
        log.warning("viewer dropped %d messages (it could not keep up)", sum(dropped.values()))
    return viewer.logged


def view_main(args: argparse.Namespace, bus=None, urdf_text: str | None = None) -> int:
    """`blightscout view [FILE.mcap] [--save FILE.rrd] [--web] [--duration S]`.

    FILE.mcap given: convert/show it; otherwise live from the bus (`bus`: a BusConfig). `--save` writes an
    .rrd; `--web` serves the web viewer on 127.0.0.1 (prints the URL, serves until Ctrl-C). Without either,
    the native viewer is spawned only when a display exists (never on a headless box)."""
    import rerun as rr

    if not args.save and not args.web and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        print("error: no display here; use --save FILE.rrd (open it elsewhere with `rerun FILE.rrd`) or --web")
        return 2
    if args.input and urdf_text is None:
        urdf_text = urdf_from_recording(args.input)
    rec = new_recording()
    server = None
    sinks = []
    partial = partial_path(args.save) if args.save else None
    if partial is not None:
        if not partial.parent.is_dir():      # Rerun's sink would fail later with a RuntimeError naming the temp file
            raise FileNotFoundError(errno.ENOENT, "no such directory for --save", str(partial.parent))
        sinks.append(rr.FileSink(str(partial)))
    if args.web:
        server = WebViewerServer()
        sinks.append(rr.GrpcSink(server.grpc_url))
        print(f"web viewer: {server.web_url}")
    if sinks:
        rec.set_sinks(*sinks)
    else:
        rec.spawn()
    rec.send_blueprint(default_blueprint())
    rec.send_recording_name(Path(args.input).stem if args.input else "live")
    stop = threading.Event()
    old = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    done = False
    try:
        viewer = BlightscoutViewer(rec, urdf_text)
        if args.input:
            counts = log_recording(viewer, args.input)
        else:
            from bus.session import BusConfig
            counts = view_live(viewer, bus or BusConfig(), getattr(args, "duration", None), stop)
        rec.flush()
        done = True
        print("logged " + ", ".join(f"{n} {t}" for t, n in sorted(counts.items())) if counts else "logged nothing")
        if server is not None and args.input:
            print("serving; Ctrl-C to stop")
            while not stop.wait(0.5):
                pass
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        rec.flush()
        rec.disconnect()
        if server is not None:
            server.close()
        if partial is not None:
            _finish_partial(partial, args.save, done)
    if args.save:
        print(f"wrote {args.save}")
    return 0
