"""metrics.csv in the paper's format, read back with the csv module."""
from __future__ import annotations

import csv

import numpy as np
import pytest

from calib.ground_truth import GroundTruth, GTMarker
from pipeline.evaluation import (
    METRICS_CSV_HEADER,
    PAPER_METRICS_CSV_HEADER,
    MetricsCsvWriter,
    PredictedSymptom,
    ViewpointMetrics,
    match_clusters,
    viewpoint_metrics,
)

GT = GroundTruth("husky/a200_base_footprint", (GTMarker(0, 0, np.zeros(3)), GTMarker(1, 1, np.array([1.0, 0, 0])),
                                               GTMarker(2, 1, np.array([2.0, 0, 0]))))


def test_header_is_the_papers_plus_the_papers_coverage():
    assert PAPER_METRICS_CSV_HEADER == ("Viewpoint,Time,Occupied_Voxels,Free_Voxels,Total_Voxels,Coverage_Percent,"
                                        "Class_ID,TP_Clusters,FP_Clusters,TP_Points,FN_Points,Precision,Recall,"
                                        "F1_Score")
    assert METRICS_CSV_HEADER == PAPER_METRICS_CSV_HEADER + ",Coverage_Paper_Percent"


def test_rows_per_viewpoint_and_class_with_the_papers_formatting(tmp_path):
    r0 = match_clusters([], GT, 0.1)
    r1 = match_clusters([PredictedSymptom(0, np.array([0.01, 0, 0])), PredictedSymptom(1, np.array([1.0, 0.02, 0])),
                         PredictedSymptom(1, np.array([5.0, 0, 0]))], GT, 0.1)
    path = tmp_path / "run" / "metrics.csv"
    with MetricsCsvWriter(path) as w:
        w.write(ViewpointMetrics(0, 0.0, 10, 90, 1.234, 1.5), r0)
        w.write(ViewpointMetrics(1, 12.34567, 120, 3000, 45.678, 49.999), r1)
        # rows are on disk as soon as a viewpoint is written
        assert path.read_text().count("\n") == 1 + 2 * 2
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert ",".join(rows[0]) == METRICS_CSV_HEADER
    assert len(rows) == 1 + 2 * 2 and all(len(r) == 15 for r in rows)
    assert rows[1] == ["0", "0.000", "10", "90", "100", "1.23", "0", "0", "0", "0", "1",
                       "0.0000", "0.0000", "0.0000", "1.50"]
    # viewpoint 1, canker: TP_c 1, FP 1 (the far one), TP_p 1, FN 1 (GT 2 unseen)
    assert rows[4] == ["1", "12.346", "120", "3000", "3120", "45.68", "1", "1", "1", "1", "1",
                       "0.5000", "0.5000", "0.5000", "50.00"]
    assert rows[3][6] == "0" and rows[3][-2] == "1.0000"


def test_strict_writer_and_a_viewpoint_without_classes(tmp_path):
    gt2 = GroundTruth("map", (GTMarker(0, 0, np.zeros(3)), GTMarker(1, 0, np.array([0.15, 0, 0]))))
    r = match_clusters([PredictedSymptom(0, np.array([0.075, 0, 0]))], gt2, 0.1)
    with MetricsCsvWriter(tmp_path / "paper.csv") as wp, MetricsCsvWriter(tmp_path / "strict.csv", "strict") as ws:
        for w in (wp, ws):
            w.write(ViewpointMetrics(0, 0.0, 1, 2, 0.5), r)
            w.write(ViewpointMetrics(1, 1.0, 1, 2, 0.5), None)
    paper = (tmp_path / "paper.csv").read_text().splitlines()
    strict = (tmp_path / "strict.csv").read_text().splitlines()
    assert paper[1].split(",")[7] == "2"          # TP_Clusters double counted
    assert strict[1].split(",")[7] == "1"         # one-to-one
    assert paper[2] == "1,1.000,1,2,3,0.50,,,,,,,,,"  # no paper coverage given: an empty last cell
    assert len(paper[2].split(",")) == 15


def test_writer_rejects_bad_input(tmp_path):
    with pytest.raises(ValueError, match="counting"):
        MetricsCsvWriter(tmp_path / "x.csv", counting="loose")
    w = MetricsCsvWriter(tmp_path / "m.csv")
    w.write(ViewpointMetrics(0, 0.0, 0, 0, 0.0), None)
    with pytest.raises(ValueError, match="viewpoint must increase"):
        w.write(ViewpointMetrics(0, 1.0, 0, 0, 0.0), None)
    w.close()
    with pytest.raises(ValueError, match="closed"):
        w.write(ViewpointMetrics(1, 1.0, 0, 0, 0.0), None)


def test_viewpoint_metrics_from_the_real_map():
    grid_mod = pytest.importorskip("pipeline.mapping.grid")
    g = grid_mod.SemanticOccupancyGrid(np.array([-0.2, -0.2, 0.0]), np.array([0.2, 0.2, 0.4]))
    vm0 = viewpoint_metrics(0, 0.0, g)
    assert (vm0.occupied_voxels, vm0.free_voxels, vm0.coverage_percent) == (0, 0, 0.0)
    g.integrate(np.array([[0.1, 0.1, 0.3]]), np.array([-1]), np.array([0.5], np.float32), np.zeros(1, bool),
                np.array([-0.15, -0.15, 0.05]))
    vm1 = viewpoint_metrics(1, 1.0, g)
    c = g.counts()
    assert (vm1.occupied_voxels, vm1.free_voxels) == (c.occupied, c.free)
    assert vm1.occupied_voxels == 1 and vm1.free_voxels > 0
    assert vm1.coverage_percent == pytest.approx(100.0 * g.coverage())
    # the paper's: every known voxel of the key-inclusive box over volume / res^3
    known = int(g.observed.sum())
    assert vm1.coverage_paper_percent == pytest.approx(100.0 * known / (0.4 * 0.4 * 0.4 / 0.04 ** 3))
    assert vm1.coverage_paper_percent >= vm1.coverage_percent


def test_paper_coverage_counts_the_whole_key_inclusive_box_and_can_exceed_100():
    """A fully known grid: ours is exactly 100 %, the paper's is box voxels / (volume / res^3) > 100 %."""
    grid_mod = pytest.importorskip("pipeline.mapping.grid")
    g = grid_mod.SemanticOccupancyGrid(np.array([-0.5, -1.5, 0.1]), np.array([0.5, -0.5, 1.2]))
    g._observed[:] = True
    n_box = int(np.prod(g.shape))
    assert g.coverage() == 1.0
    assert g.coverage_paper() == pytest.approx(n_box / (1.0 * 1.0 * 1.1 / 0.04 ** 3))
    assert 1.0 < g.coverage_paper() < 1.2


def test_append_to_a_file_with_the_papers_14_columns_keeps_its_format(tmp_path):
    path = tmp_path / "metrics.csv"
    path.write_text(PAPER_METRICS_CSV_HEADER + "\n0,0.000,1,1,2,1.00,,,,,,,,\n")
    with MetricsCsvWriter(path, append=True) as w:
        w.write(ViewpointMetrics(1, 1.0, 1, 1, 1.0, 1.2), None)
    lines = path.read_text().splitlines()
    assert lines[0] == PAPER_METRICS_CSV_HEADER and lines[2] == "1,1.000,1,1,2,1.00,,,,,,,,"


def test_append_continues_a_resumed_run(tmp_path):
    path = tmp_path / "metrics.csv"
    with MetricsCsvWriter(path) as w:
        w.write(ViewpointMetrics(0, 0.0, 1, 1, 1.0), None)
        w.write(ViewpointMetrics(1, 1.0, 1, 1, 1.0), None)
    with MetricsCsvWriter(path, append=True) as w:
        with pytest.raises(ValueError, match="viewpoint must increase"):
            w.write(ViewpointMetrics(1, 2.0, 1, 1, 1.0), None)
        w.write(ViewpointMetrics(2, 2.0, 1, 1, 1.0), None)
    lines = path.read_text().splitlines()
    assert lines[0] == METRICS_CSV_HEADER and lines.count(METRICS_CSV_HEADER) == 1
    assert [ln.split(",")[0] for ln in lines[1:]] == ["0", "1", "2"]
    with MetricsCsvWriter(tmp_path / "new.csv", append=True) as w:     # nothing to continue: fresh file
        w.write(ViewpointMetrics(0, 0.0, 0, 0, 0.0), None)
    assert (tmp_path / "new.csv").read_text().splitlines()[0] == METRICS_CSV_HEADER
    (tmp_path / "other.csv").write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="header"):
        MetricsCsvWriter(tmp_path / "other.csv", append=True)


def test_simulated_flag_comes_after_the_papers_coverage(tmp_path):
    with MetricsCsvWriter(tmp_path / "m.csv", simulated=True) as w:
        w.write(ViewpointMetrics(0, 0.0, 1, 1, 1.0, 1.25), None)
    lines = (tmp_path / "m.csv").read_text().splitlines()
    assert lines[0] == METRICS_CSV_HEADER + ",Simulated"
    assert lines[1] == "0,0.000,1,1,2,1.00,,,,,,,,,1.25,1"
    with MetricsCsvWriter(tmp_path / "m.csv", append=True, simulated=True) as w:
        w.write(ViewpointMetrics(1, 1.0, 1, 1, 1.0, 1.5), None)
    assert (tmp_path / "m.csv").read_text().splitlines()[2] == "1,1.000,1,1,2,1.00,,,,,,,,,1.50,1"
