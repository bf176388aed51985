"""`blightscout sim tree|render`: export SIMULATED trees and render stereo pairs from joint angles."""
from __future__ import annotations

import argparse

import numpy as np


def _tree(n: int, seed: int):
    from mocks.sim.benchmark_trees import benchmark_tree, random_tree

    return benchmark_tree(n) if n > 0 else random_tree(seed)


def run(args: argparse.Namespace) -> int:
    if args.sim_verb == "tree":
        from mocks.sim.export import export_tree

        tree = _tree(args.tree, args.seed)
        paths = export_tree(tree, args.out)
        gt = tree.ground_truth
        print(f"SIMULATED {tree.name}: {len(tree.mesh.faces):,} triangles, {gt.count(0)} shepherd's crooks, "
              f"{gt.count(1)} cankers, ROI {np.round(tree.roi_min, 3).tolist()} -> {np.round(tree.roi_max, 3).tolist()}")
        for kind, p in paths.items():
            print(f"  {kind:8s} {p}")
        return 0
    if args.sim_verb == "render":
        from mocks.sim.export import render_stereo_from_joints

        try:
            q = np.deg2rad([float(v) for v in args.joints_deg.split(",")])
            w, h = (int(v) for v in args.size.lower().split("x"))
            if q.shape != (6,):
                raise ValueError
        except ValueError:
            print(f"--joints-deg / --size: expected six numbers and WxH, got {args.joints_deg!r}, {args.size!r}")
            return 2
        frame, paths = render_stereo_from_joints(_tree(args.tree, args.seed), q, width=w, height=h, out_dir=args.out)
        visible = sorted(int(i) for i in np.unique(frame.instance_ids_left) if i >= 0)
        print(f"SIMULATED stereo pair {w}x{h} at q = {args.joints_deg} deg; symptoms in view: {visible or 'none'}")
        for kind, p in paths.items():
            print(f"  {kind:12s} {p}")
        return 0
    print("usage: blightscout sim tree|render (see --help)")
    return 2
