"""OctoMap's own ray traversals timed in C++ (benchmarks/native/octomap_loops.cpp), the fair ray baseline.

octomap-python has no batch ray call: `castRay` from a Python loop pays ~2 us of call overhead per ray,
which is most of its time on short rays. This module compiles a small C++ file against the OctoMap 1.10
headers and library installed with octomap-python (the cmeel packages) into a cache folder, loads it with
ctypes and times OctoMap's `castRay` and the paper's sampled marching (`search()` per sample) in C++ loops.
`load()` raises NativeUnavailable with one line saying why (no compiler, no headers) instead.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sysconfig
from pathlib import Path

import numpy as np

SOURCE = Path(__file__).with_name("native") / "octomap_loops.cpp"


class NativeUnavailable(RuntimeError):
    """The C++ baseline cannot be built here; the message says why."""


def _prefix() -> Path:
    p = Path(sysconfig.get_paths()["purelib"]) / "cmeel.prefix"
    if not (p / "include" / "octomap" / "OcTree.h").exists():
        raise NativeUnavailable(f"OctoMap headers not found under {p}/include (pip install octomap-python)")
    return p


def _build() -> Path:
    prefix = _prefix()
    cxx = shutil.which(os.environ.get("CXX", "g++"))
    if cxx is None:
        raise NativeUnavailable("no C++ compiler (g++ or $CXX) on PATH")
    src = SOURCE.read_bytes()
    tag = hashlib.sha256(src + str(prefix).encode()).hexdigest()[:16]
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "blightscout" / "octomap_native"
    lib = cache / f"octomap_loops_{tag}.so"
    if lib.exists():
        return lib
    cache.mkdir(parents=True, exist_ok=True)
    tmp = lib.with_suffix(f".{os.getpid()}.tmp")
    cmd = [cxx, "-O3", "-std=c++17", "-shared", "-fPIC", f"-I{prefix / 'include'}", str(SOURCE), "-o", str(tmp),
           f"-L{prefix / 'lib'}", "-loctomap", "-loctomath", f"-Wl,-rpath,{prefix / 'lib'}"]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        raise NativeUnavailable(f"building {SOURCE.name} failed: {r.stderr.strip().splitlines()[-1:]}")
    tmp.replace(lib)
    return lib


class NativeOcTree:
    """An OctoMap OcTree in C++ holding given voxels, with batch castRay and paper marching (timed in C++)."""

    def __init__(self, lib: ctypes.CDLL, cfg, centers: np.ndarray, log_odds: np.ndarray) -> None:
        self._lib = lib
        self._tree = lib.tree_new(cfg.resolution_m, cfg.prob_hit, cfg.prob_miss, cfg.clamp_min, cfg.clamp_max,
                                  cfg.occupancy_threshold)
        c = np.ascontiguousarray(centers, dtype=np.float64)
        v = np.ascontiguousarray(log_odds, dtype=np.float32)
        lib.tree_set(self._tree, len(c), c.ctypes.data, v.ctypes.data)

    def close(self) -> None:
        if self._tree:
            self._lib.tree_free(self._tree)
            self._tree = None

    def cast_rays(self, origins, dirs, max_range: float) -> tuple[float, float, np.ndarray, np.ndarray]:
        """(wall and CPU seconds of the C++ loop, hit (R,) bool, end (R,3)) of castRay(ignoreUnknownCells=true)."""
        o = np.ascontiguousarray(origins, dtype=np.float64)
        d = np.ascontiguousarray(dirs, dtype=np.float64)
        hit = np.zeros(len(o), dtype=np.uint8)
        end = np.zeros((len(o), 3))
        cpu = ctypes.c_double()
        s = self._lib.cast_rays(self._tree, len(o), o.ctypes.data, d.ctypes.data, float(max_range), hit.ctypes.data,
                                end.ctypes.data, ctypes.byref(cpu))
        return s, cpu.value, hit.astype(bool), end

    def march_rays(self, origins, dirs, step_m: float, n_samples: int, key_min, key_max
                   ) -> tuple[float, float, np.ndarray, np.ndarray]:
        """(wall and CPU seconds of the C++ loop, unknown counts (R,), hit (R,) bool) of the paper's marching."""
        o = np.ascontiguousarray(origins, dtype=np.float64)
        d = np.ascontiguousarray(dirs, dtype=np.float64)
        kmin = np.ascontiguousarray(key_min, dtype=np.int64)
        kmax = np.ascontiguousarray(key_max, dtype=np.int64)
        unknown = np.zeros(len(o), dtype=np.int32)
        hit = np.zeros(len(o), dtype=np.uint8)
        cpu = ctypes.c_double()
        s = self._lib.march_rays(self._tree, len(o), o.ctypes.data, d.ctypes.data, float(step_m), int(n_samples),
                                 kmin.ctypes.data, kmax.ctypes.data, unknown.ctypes.data, hit.ctypes.data,
                                 ctypes.byref(cpu))
        return s, cpu.value, unknown, hit.astype(bool)


def load() -> ctypes.CDLL:
    """The compiled baseline library (built once into ~/.cache/blightscout/octomap_native)."""
    lib = ctypes.CDLL(str(_build()))
    vp, i64, dbl = ctypes.c_void_p, ctypes.c_int64, ctypes.c_double
    lib.tree_new.restype = vp
    lib.tree_new.argtypes = [dbl] * 6
    lib.tree_free.argtypes = [vp]
    lib.tree_set.argtypes = [vp, i64, vp, vp]
    lib.cast_rays.restype = dbl
    lib.cast_rays.argtypes = [vp, i64, vp, vp, dbl, vp, vp, vp]
    lib.march_rays.restype = dbl
    lib.march_rays.argtypes = [vp, i64, vp, vp, dbl, i64, vp, vp, vp, vp, vp]
    return lib
