"""Bundled data files are the reference files, byte for byte, on every machine.

The rig's calibration, the paper's ground-truth YAML and the Firefly camera settings are copied verbatim from
shared/reference/data. Their SHA-256 is pinned here, so the check runs on a fresh clone without the shared
folder; where ``../shared`` is present, the copies are also compared with it directly.
"""
from __future__ import annotations

import hashlib

import pytest

from tests.shared_data import REPO_ROOT, reference_data_dir

#: bundled path (relative to the repository) -> (path under shared/reference/data, SHA-256 of both)
BUNDLED = {
    "calib/data/firefly_left.yaml": (
        "calibs/firefly_left.yaml", "2eea593ff1a20965c2230e86d06d06ac76dbf9707bf174641e00ca27074591b8"),
    "calib/data/firefly_right.yaml": (
        "calibs/firefly_right.yaml", "98871c63cb8580d0f024ee2739e3bc425a93c1a140dd5d102698aff9ced5e57e"),
    "calib/data/gt/aruco_gt_points_lab.yaml": (
        "gt_points/aruco_gt_points_lab.yaml", "378a23e4bcc5ab93f9463b7271d11fe01238d313bd6e467564eb774ccd53cd80"),
    "calib/data/gt/sim_tree_1_gt.yaml": (
        "gt_points/sim_tree_1_gt.yaml", "e2ce88f367ec1e6782b50d0c5c170c26f53efd1e716ca4c6a1d3887bc4d9a20b"),
    "calib/data/gt/sim_tree_2_gt.yaml": (
        "gt_points/sim_tree_2_gt.yaml", "2400730effaa7111542c350b0b53bea19a20090f17c80ee9473fa8496f917c4e"),
    "calib/data/gt/sim_tree_3_gt.yaml": (
        "gt_points/sim_tree_3_gt.yaml", "46eb1a8025038827424a346712b26d0b25462a2dd7a3687be3ad8c9d54c891bf"),
    "calib/data/gt/sim_tree_4_gt.yaml": (
        "gt_points/sim_tree_4_gt.yaml", "6be8740710a4440ab6805167e59e62497fd895681bde01ebf0f41f3889b7c48d"),
    "calib/data/gt/sim_tree_5_gt.yaml": (
        "gt_points/sim_tree_5_gt.yaml", "7c2214496506ff43ce12629943ec2b4759ae99dd3c697f6700c96858ad133402"),
    "drivers/data/firefly_config_spinnaker.yaml": (
        "firefly_config_spinnaker.yaml", "d46e91ff26352d49ed2f8a5c30561e774a4ad24db4fdfb88982a2e9dbed17736"),
}


def _sha256(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("bundled", sorted(BUNDLED))
def test_bundled_file_is_the_reference_copy(bundled):
    path = REPO_ROOT / bundled
    ref_name, digest = BUNDLED[bundled]
    assert _sha256(path) == digest, f"{bundled} is no longer the reference file {ref_name} verbatim"
    ref_dir = reference_data_dir()
    if ref_dir is not None:  # the shared folder beside the checkout: compare with it as well
        assert path.read_bytes() == (ref_dir / ref_name).read_bytes(), f"{bundled} differs from {ref_dir / ref_name}"


def test_every_bundled_data_file_is_listed():
    """A data file added to a package's data folder gets its reference entry here."""
    on_disk = {str(p.relative_to(REPO_ROOT))
               for d in ("calib/data", "drivers/data") for p in (REPO_ROOT / d).rglob("*.yaml")}
    assert on_disk == set(BUNDLED)
