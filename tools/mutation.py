"""Mutation check of the core modules with cosmic-ray (dev extra): do the tests fail when the code is wrong?

    python -m tools.mutation                       # every core module, a sample of 40 mutants each
    python -m tools.mutation matching arm_checks --sample 0   # all mutants of two modules
    python -m tools.mutation --list                # the core modules and the tests run against each

For each module: the tracked files are copied to a temporary directory (the checkout is never mutated), a
cosmic-ray session is initialised there with the module and its own test files (CORE_MODULES), a random
sample of the mutants is kept (seeded: the same sample every time), and each kept mutant is tested. A mutant is
*killed* when the tests fail, *survived* when they pass; the score is killed / (killed + survived). Survivors
are printed with their diffs: each gets a test, or a reason why it is equivalent (README, Development).

Mutants of numba kernels recompile on import (tens of seconds each): sample those sparingly.
"""
from __future__ import annotations

import argparse
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class CoreModule:
    """A module to mutate and the test files that should catch its mutants (run with -x, fastest first)."""

    path: str
    tests: tuple[str, ...]


CORE_MODULES: dict[str, CoreModule] = {
    "kernels": CoreModule("pipeline/mapping/kernels.py",
                          ("tests/pipeline/mapping/test_fusion.py", "tests/pipeline/mapping/test_queries.py",
                           "tests/pipeline/mapping/test_octomap_agreement.py")),
    "matching": CoreModule("pipeline/evaluation/matching.py",
                           ("tests/pipeline/evaluation/test_evaluation_matching.py",
                            "tests/pipeline/evaluation/test_evaluation_outputs.py")),
    "trigger_board": CoreModule("drivers/trigger_board.py", ("tests/drivers/test_trigger_board.py",)),
    "arm_checks": CoreModule("drivers/arm_checks.py", ("tests/drivers/test_arm_checks.py",)),
    "interlock": CoreModule("drivers/interlock.py", ("tests/drivers/test_interlock.py",)),
    "base_controller": CoreModule("drivers/base_controller.py", ("tests/drivers/test_base_controller.py",)),
    "recover": CoreModule("recorder/recover.py", ("tests/recorder/test_recover_damage.py",
                                                  "tests/recorder/test_recorder_crash.py")),
    "report": CoreModule("pipeline/report/symptoms.py", ("tests/pipeline/report/test_outputs.py",)),
    "report_facts": CoreModule("pipeline/report/facts.py", ("tests/pipeline/report/test_facts.py",
                                                            "tests/pipeline/report/test_outputs.py")),
    "report_labels": CoreModule("pipeline/report/labels.py", ("tests/pipeline/report/test_labels.py",)),
}


def _copy_checkout(dest: Path, rev: str | None = None) -> None:
    """Copy the tracked files as they are in the working tree, or as of commit `rev`, to dest."""
    if rev is not None:
        archive = subprocess.run(["git", "archive", rev], cwd=REPO_ROOT, capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
        return
    files = subprocess.run(["git", "ls-files", "-z"], cwd=REPO_ROOT, capture_output=True, check=True).stdout
    for rel in filter(None, files.decode().split("\0")):
        src = REPO_ROOT / rel
        if src.is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / rel)


def _test_command(tests: list[str]) -> list[str]:
    return [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests]


def _config(mod: CoreModule, tests: list[str], timeout_s: float) -> str:
    return (f'[cosmic-ray]\nmodule-path = "{mod.path}"\ntimeout = {timeout_s:.0f}\nexcluded-modules = []\n'
            f'test-command = "{" ".join(_test_command(tests))}"\n\n[cosmic-ray.distributor]\nname = "local"\n')


def _sample(session: Path, keep: int, seed: int) -> tuple[int, int]:
    """Mark all but `keep` randomly chosen mutants of the session as skipped; (total, kept)."""
    from cosmic_ray.work_db import use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    with use_db(str(session)) as db:
        # ordered by what each mutant is (job ids are random): the same source gives the same sample
        items = sorted(db.pending_work_items, key=lambda w: [(str(m.module_path), m.operator_name, m.occurrence,
                                                                tuple(m.start_pos)) for m in w.mutations])
        if keep <= 0 or keep >= len(items):
            return len(items), len(items)
        chosen = set(w.job_id for w in random.Random(seed).sample(items, keep))
        skipped = [w.job_id for w in items if w.job_id not in chosen]
        db.set_multiple_results(skipped, WorkResult(worker_outcome=WorkerOutcome.SKIPPED))
        return len(items), keep


@dataclass
class Score:
    name: str
    total: int
    tested: int
    killed: int
    survived: int
    other: int  # incompetent (the mutant does not import), abnormal, exception
    seconds: float
    survivors: list[str]

    @property
    def score(self) -> float:
        return self.killed / (self.killed + self.survived) if self.killed + self.survived else float("nan")


def run_module(name: str, sample: int, seed: int, work: Path, rev: str | None = None) -> Score | None:
    from cosmic_ray.work_db import use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    mod = CORE_MODULES[name]
    tree = work / name
    tree.mkdir(parents=True)
    _copy_checkout(tree, rev)
    tests = [t for t in mod.tests if (tree / t).is_file()]
    if not tests or not (tree / mod.path).is_file():
        print(f"{name}: {mod.path} or its tests are not in this tree; skipped", flush=True)
        return None
    cfg, session = tree / "cosmic-ray.toml", tree / "session.sqlite"
    env = dict(os.environ, PYTHONPATH=str(tree), NUMBA_CACHE_DIR=str(tree / ".numba_cache"), MPLBACKEND="Agg")
    t0 = time.monotonic()
    # Baseline without a mutation, which also fills the copy's numba cache (minutes on a busy machine): each
    # mutant then gets three times the warm duration (plus 30 s) before it counts as a timeout.
    base = subprocess.run(_test_command(tests), cwd=tree, env=env, capture_output=True, text=True, timeout=3600)
    if base.returncode != 0:
        raise SystemExit(f"{name}: the tests fail without any mutation:\n{base.stdout[-3000:]}{base.stderr[-2000:]}")
    t1 = time.monotonic()
    subprocess.run(_test_command(tests), cwd=tree, env=env, capture_output=True, check=True, timeout=3600)
    cfg.write_text(_config(mod, tests, 3.0 * (time.monotonic() - t1) + 30.0))
    subprocess.run([sys.executable, "-m", "cosmic_ray.cli", "init", str(cfg), str(session)], cwd=tree, env=env,
                   check=True, capture_output=True)
    total, kept = _sample(session, sample, seed)
    print(f"{name}: {kept} of {total} mutants of {mod.path} against {', '.join(tests)}", flush=True)
    subprocess.run([sys.executable, "-m", "cosmic_ray.cli", "exec", str(cfg), str(session)], cwd=tree, env=env,
                   check=True)
    killed = survived = other = 0
    survivors: list[str] = []
    with use_db(str(session)) as db:
        for item, result in db.completed_work_items:
            if result.worker_outcome == WorkerOutcome.SKIPPED:
                continue
            if result.worker_outcome == WorkerOutcome.NORMAL and result.test_outcome == TestOutcome.KILLED:
                killed += 1
            elif result.worker_outcome == WorkerOutcome.NORMAL and result.test_outcome == TestOutcome.SURVIVED:
                survived += 1
                m = item.mutations[0]
                survivors.append(f"--- {m.module_path}:{m.start_pos[0]} {m.operator_name}\n{result.diff or ''}")
            else:
                other += 1
    return Score(name, total, kept, killed, survived, other, time.monotonic() - t0, survivors)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("modules", nargs="*", help=f"core modules (default all): {', '.join(CORE_MODULES)}")
    ap.add_argument("--sample", type=int, default=40, help="mutants tested per module, 0 = all (default 40)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the sample (default 0)")
    ap.add_argument("--rev", help="test the tree of this commit instead of the working tree (a before/after score)")
    ap.add_argument("--list", action="store_true", help="list the core modules and their tests")
    a = ap.parse_args(argv)
    if a.list:
        for n, m in CORE_MODULES.items():
            print(f"{n:14s} {m.path:36s} {' '.join(m.tests)}")
        return 0
    unknown = [n for n in a.modules if n not in CORE_MODULES]
    if unknown:
        ap.error(f"unknown module(s) {', '.join(unknown)}; known: {', '.join(CORE_MODULES)}")
    try:
        import cosmic_ray  # noqa: F401
    except ImportError:
        print("mutation: cosmic-ray is not installed: pip install -e '.[dev]'", file=sys.stderr)
        return 2
    scores = []
    with tempfile.TemporaryDirectory(prefix="blightscout-mutation-") as tmp:
        for name in a.modules or list(CORE_MODULES):
            s = run_module(name, a.sample, a.seed, Path(tmp), a.rev)
            if s is not None:
                scores.append(s)
    for s in scores:
        for text in s.survivors:
            print(text)
    print(f"\n{'module':14s} {'mutants':>8s} {'tested':>7s} {'killed':>7s} {'survived':>9s} {'other':>6s} "
          f"{'score':>6s} {'time':>7s}")
    for s in scores:
        print(f"{s.name:14s} {s.total:8d} {s.tested:7d} {s.killed:7d} {s.survived:9d} {s.other:6d} "
              f"{s.score:6.0%} {s.seconds:6.0f}s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
