"""`blightscout sim tree|render|dataset`: export SIMULATED trees, render stereo pairs from joint angles, render
a YOLO-seg training set (mocks/sim/dataset.py)."""
from __future__ import annotations

import argparse
import sys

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
    if args.sim_verb == "dataset":
        return _dataset(args)
    print("usage: blightscout sim tree|render|dataset (see --help)")
    return 2


def _dataset(args: argparse.Namespace) -> int:
    from mocks.sim.dataset import DatasetOptions, print_progress, write_dataset

    try:
        w, h = (int(v) for v in args.size.lower().split("x"))
    except ValueError as e:
        print(f"blightscout sim dataset: --size {args.size!r}: {e} (--size is WxH, e.g. 448x336)", file=sys.stderr)
        return 2
    try:
        opts = DatasetOptions(train_trees=args.train_trees, val_trees=args.val_trees, views_per_tree=args.views,
                              seed=args.seed, width=w, height=h, min_distance_m=args.min_distance,
                              max_distance_m=args.max_distance, symptom_view_fraction=args.symptom_fraction,
                              crook_view_fraction=args.crook_fraction)
    except ValueError as e:
        print(f"blightscout sim dataset: {e}", file=sys.stderr)
        return 2
    try:
        summary = write_dataset(opts, args.out, print_progress)
    except FileExistsError as e:
        print(f"blightscout sim dataset: {e}", file=sys.stderr)
        return 2
    for split, c in summary["splits"].items():
        lines = ", ".join(f"{n} {k}" for k, n in c["label_lines"].items())
        if not c["trees"]:
            print(f"SIMULATED {split}: no trees")
            continue
        first, last = c["tree_seeds"][0], c["tree_seeds"][-1]
        trees = f"1 tree (seed {first})" if first == last else f"{c['trees']} trees (seeds {first}-{last})"
        print(f"SIMULATED {split}: {c['images']} images of {trees}, {c['images_with_symptoms']} with symptoms; "
              f"label polygons: {lines}")
    print(f"data YAML: {args.out}/data.yaml")
    return 0
