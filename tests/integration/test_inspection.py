"""End-to-end simulated inspections: every output, a fault survived, a dry run (Ctrl-C and resume are
test_stop_signals's).

Real parts throughout: nodes on real Zenoh sessions over loopback, the trigger driver against the fake
microcontroller on a pty, fake cameras rendering the simulated tree, the real xArm SDK against the fake
controller (as root), MCAP read back with the `mcap` package's own reader.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from mcap.reader import make_reader

from blightscout.app import run_inspection
from blightscout.config import load_config
from blightscout.config_loader import merge
from tests.integration.conftest import SMALL_WORKSPACE


def _cfg(**sections):
    return load_config(None, merge(SMALL_WORKSPACE, sections))


def _topics(mcap_path: Path) -> dict[str, int]:
    with open(mcap_path, "rb") as f:
        summary = make_reader(f).get_summary()
    counts = summary.statistics.channel_message_counts
    return {ch.topic: counts.get(cid, 0) for cid, ch in summary.channels.items()}


def _capture_stamps(mcap_path: Path, robot: str = "sim") -> dict[str, list[int]]:
    """Per camera topic, the trigger stamp (ns) of every record: the images' header stamps (they are stamped at
    the trigger) and the pairings' trigger_stamp_ns, decoded from the file's own schemas by mcap_protobuf (not
    our generated classes)."""
    from mcap_protobuf.decoder import DecoderFactory

    names = {f"blightscout/{robot}/drivers/camera/{k}": k for k in ("left/image_raw", "right/image_raw", "stereo")}
    out: dict[str, list[int]] = {k: [] for k in names.values()}
    with open(mcap_path, "rb") as f:
        for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=list(names)):
            k = names[channel.topic]
            out[k].append(msg.trigger_stamp_ns if k == "stereo"
                          else msg.timestamp.seconds * 1_000_000_000 + msg.timestamp.nanos)
    return out


@pytest.mark.slow
@pytest.mark.timeout(1200)  # the session's shared run may be built here: a cold numba cache compiles every kernel
def test_simulated_inspection_writes_every_output_and_finds_symptoms(tree3_run):
    """The session's shared run (tests/integration/conftest.tree3_run: tree 3, 5 views, simulated arm), which
    test_inspection_accuracy and test_recording_tools read as well."""
    r, tmp_path, cfg = tree3_run
    assert cfg.run.viewpoints == 5 and cfg.sim.tree == 3 and cfg.drivers.arm == "simulated"
    assert r.state == "completed" and r.views == 5
    assert r.mean_f1 is not None and r.mean_f1 > 0, "the oracle detector should find something in 5 views"
    for name in ("config.toml", "recording.mcap", "map.npz", "map.bt", "map.ot", "symptoms.csv", "symptoms.json",
                 "metrics.csv", "timing.csv", "report.html", "run.json", "plots/map_projections.png",
                 "plots/metrics.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    metrics = (tmp_path / "metrics.csv").read_text().splitlines()
    assert metrics[0].startswith("Viewpoint,Time,Occupied_Voxels") and len(metrics) == 1 + 5 * 2  # 2 GT classes
    sym = json.loads((tmp_path / "symptoms.json").read_text())
    assert sym["type"] == "FeatureCollection" and len(sym["features"]) == r.symptoms > 0
    assert "SIMULATED" in (tmp_path / "report.html").read_text()
    topics = _topics(tmp_path / "recording.mcap")
    assert topics["blightscout/sim/drivers/camera/stereo"] == 5
    # every image of every capture the run used: left = right = pair records, the same triggers
    stamps = _capture_stamps(tmp_path / "recording.mcap")
    assert sorted(stamps["left/image_raw"]) == sorted(stamps["right/image_raw"]) == sorted(stamps["stereo"]), stamps
    assert len(set(stamps["stereo"])) == 5
    assert topics["blightscout/sim/pipeline/evaluation/metrics"] == 5
    assert topics["blightscout/sim/drivers/arm/joint_state"] > 10


@pytest.mark.slow
@pytest.mark.root
def test_a_fault_injected_in_the_fake_arm_mid_move_is_survived(tmp_path):
    """Real SDK + fake controller: C31 (collision current) a few servo commands into the move to viewpoint 1;
    the arm holds, the fault is published and recorded, the operator resumes, and the run completes."""
    if os.geteuid() != 0:
        pytest.skip("binding the fake controller's port 502 on 127.0.0.N needs root")
    cfg = _cfg(run={"viewpoints": 4}, sim={"tree": 3, "width": 160, "height": 120},   # the arm's path: small images
               drivers={"arm": "fake-xarm"})
    answers = []

    def on_fault(result):
        answers.append(result)
        return True

    def on_drivers(drivers):
        # the fake starts at the home pose, so the first streamed trajectory is the move to viewpoint 1
        drivers.fake_controller.inject_error(31, after_servo_commands=5)

    r = run_inspection(cfg, tmp_path, progress=False, on_fault=on_fault, on_drivers=on_drivers)
    assert answers and answers[0].fault.code == 31, "the fault reached the operator callback"
    assert r.faults and r.state == "completed" and r.views == 4
    assert _topics(tmp_path / "recording.mcap").get("blightscout/sim/drivers/arm/fault", 0) >= 1
    status = json.loads((tmp_path / "run.json").read_text())
    assert status["faults"] == r.faults
    page = (tmp_path / "report.html").read_text()
    assert "Warnings and faults during the run" in page and "(code 31)" in page, "the operator's events reach the report"


@pytest.mark.slow
def test_dry_run_plans_every_view_and_moves_nothing(dry_run_cli):
    """The session's shared dry run (tests/integration/conftest.dry_run_cli: `inspect --dry-run`, tree 3, 3 views,
    recording on), whose terminal output test_operator_terminal reads and whose report test_report_browser opens."""
    _, _, _, tmp_path = dry_run_cli
    status = json.loads((tmp_path / "run.json").read_text())
    assert status["state"] == "completed" and status["next_viewpoint"] == 3, status
    topics = _topics(tmp_path / "recording.mcap")
    assert topics["blightscout/sim/drivers/camera/stereo"] == 1, "a dry run observes once"
    assert topics["blightscout/sim/pipeline/planning/viewpoint"] == 2
    from mcap.reader import make_reader as mr
    from mcap_protobuf.decoder import DecoderFactory

    with open(tmp_path / "recording.mcap", "rb") as f:
        q = [list(msg.position) for _, _, _, msg in mr(f, decoder_factories=[DecoderFactory()])
             .iter_decoded_messages(topics=["blightscout/sim/drivers/arm/joint_state"])]
    assert len(q) > 5 and max(abs(a - b) for a, b in zip(q[0], q[-1])) < 1e-9, "the arm never moved"


def test_a_run_killed_while_writing_its_outputs_resumes_into_them_without_a_view(tree3_run, tmp_path):
    """The shared run as a kill -9 after its loop had ended would leave it (run.json "running" with
    "loop_ended", no outputs yet): the resume takes no view and starts no drivers (no recording, the journal
    unchanged), hands the outputs back (outputs_behind: the row's way), and write() puts every one in place with
    the loop's own outcome; run.json forgets loop_ended, so a later resume would inspect again."""
    import shutil

    from blightscout.app import OutputsBehind
    from blightscout.rundir import read_status

    r, src, cfg = tree3_run
    run = tmp_path / "run"
    shutil.copytree(src, run, ignore=shutil.ignore_patterns("run.lock"))
    st = json.loads((run / "run.json").read_text())
    segs = st["segments"]
    segs[-1].update(how="running", ended=None)
    st.update(state="running", pid=999999999, segments=segs,
              loop_ended={"state": "completed", "reason": "view budget of 5 reached", "stopped_by": "view_budget"})
    (run / "run.json").write_text(json.dumps(st))
    for name in ("report.html", "symptoms.csv", "map.npz", "instances.csv"):
        (run / name).unlink()
    shutil.rmtree(run / "plots")
    views_before = (run / "views.jsonl").read_bytes()
    recordings = sorted(p.name for p in run.glob("recording*.mcap"))

    pending = run_inspection(cfg, run, resume_from=run, progress=False, on_fault=None, outputs_behind=True)
    assert isinstance(pending, OutputsBehind)
    assert (pending.state, pending.views) == ("completed", 5)
    assert read_status(run)["loop_ended"]["state"] == "completed" and not (run / "report.html").exists()
    res = pending.write()
    assert res.state == "completed" and res.views == 5 and res.symptoms == r.symptoms
    for name in ("report.html", "symptoms.csv", "map.npz", "instances.csv", "plots/timing.png"):
        assert (run / name).stat().st_size > 0, name
    st = read_status(run)
    assert st["state"] == "completed" and st.get("loop_ended") is None and st["pid"] is None
    assert [s["how"] for s in st["segments"]][-2:] == ["killed", "completed"]
    assert st["segments"][-1]["first_viewpoint"] == 5 and st["segments"][-1].get("recording") is None
    assert (run / "views.jsonl").read_bytes() == views_before
    assert sorted(p.name for p in run.glob("recording*.mcap")) == recordings
    assert "5 of 5 viewpoints" in (run / "report.html").read_text()
