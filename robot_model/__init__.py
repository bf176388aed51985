"""Robot description and motion of blightscout's xArm6 + stereo camera (imports nothing else of ours).

- `xarm6`: UFACTORY constants (joint origins, modified-DH table, limits, home, IK hints), `JointLimits`.
- `trajectory`: `TimedTrajectory` (t_s, q, qd, qdd) with `sample`, `duration_s`, `check_limits`.
- `config`: `RobotConfig` ([robot]: mounts, workspace box, base boxes, roll constraint) with `IKOptions`,
  `CollisionOptions`, `MotionOptions`.
- `urdf`: the URDF written from the constants and the config; `kinematics`: pinocchio `RobotModel`
  (`fk_flange`, `fk_camera`, `ik_camera`).
- `collision`: `CollisionModel` (capsules vs self, base, ground, workspace box, voxel map).
- `reachability`: `ReachabilityMap` (camera position x optical axis), `build_reachability_map`.
- `motion`: `MotionPlanner` (straight / via point / OMPL RRTConnect, Ruckig time parameterization).
"""
