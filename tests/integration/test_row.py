"""`blightscout row` end to end on a SIMULATED row of 2 trees (2 views each, 160x120 images): killed with
SIGKILL inside the second tree's inspection and resumed; the outputs agree with each other and with the trees'
own runs; a second visit, live as a ROS 2 node (--ros2), compared with the first; the report opened in a real
headless Chromium."""
from __future__ import annotations

import csv
import json
import math
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from tests.conftest import unique_loopback_hub
from tests.pipeline.report.chromium import Chromium, find_chromium

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bus"))
from ros2_peer import EXPECTED, Ros2Peer  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
DOMAIN = 14
#: what the row's ROS node publishes (inspect's topics; the peer sees them in the ROS graph while the row runs)
LIVE_PUBS = ("/joint_states", "/tf", "/tf_static", "/robot_description", "/camera/left/image_raw",
             "/camera/left/camera_info", "/map/cloud", "/map/symptoms", "/planning/views")


def _cmd(*extra: str) -> list[str]:
    from tests.conftest import free_port

    return [sys.executable, "-m", "blightscout.cli", "row", *extra, "--trees", "2", "--views", "2", "--no-record",
            "--set", "workspace.n_samples=20000", "--set", "drivers.arm='simulated'", "--set", "sim.width=160",
            "--set", "sim.height=120", "--set", f"bus.hub='tcp/127.0.0.1:{free_port()}'"]


def _run(cmd: list[str], cwd: Path, timeout: float = 480) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


def _rows(p: Path) -> list[dict]:
    return list(csv.DictReader(p.open()))


@pytest.fixture(scope="module")
def visits(tmp_path_factory, warm_kernels):   # warm_kernels: the row subprocess loads them, not compiles them
    tmp = tmp_path_factory.mktemp("row")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen(_cmd("--out", str(tmp / "runs"), "--name", "first"), cwd=tmp, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    killed = False
    deadline = time.monotonic() + 420
    while p.poll() is None and time.monotonic() < deadline:
        dirs = list((tmp / "runs").glob("*-first")) if (tmp / "runs").exists() else []
        committed = dirs[0] / "trees" / "T02" / "checkpoint" / "state.json" if dirs else None  # the commit point
        if committed is not None and committed.exists():
            p.send_signal(signal.SIGKILL)       # inside tree 2's inspection, after its first committed view
            killed = True
            break
        time.sleep(0.05)
    out = p.communicate(timeout=60)[0]
    assert killed or p.returncode == 0, out
    (first,) = list((tmp / "runs").glob("*-first"))
    resumed = _run(_cmd("--resume", str(first)), tmp) if killed else None
    if resumed is not None:
        assert resumed.returncode == 0, resumed.stdout + resumed.stderr
    # the second visit runs with --ros2, watched by an independent rmw_zenoh peer (tests/bus/ros2_peer.py)
    ep = unique_loopback_hub(17447)
    peer = Ros2Peer([], domain_id=DOMAIN, listen=[ep])
    taps: list[tuple[str, bytes]] = []
    sub = peer.session.declare_subscriber(f"{DOMAIN}/**", lambda s: taps.append((str(s.key_expr),
                                                                                  s.payload.to_bytes())))
    try:
        env2 = {**env, "ROS_DOMAIN_ID": str(DOMAIN), "ZENOH_CONFIG_OVERRIDE": f'connect/endpoints=["{ep}"]',
                "ZENOH_ROUTER_CHECK_ATTEMPTS": "-1"}
        p2 = subprocess.Popen(_cmd("--out", str(tmp / "runs"), "--name", "second", "--compare", str(first), "--ros2"),
                              cwd=tmp, env=env2, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        def live(g) -> bool:
            return set(LIVE_PUBS) <= {e.topic for e in g if e.kind == "MP" and e.node == "blightscout"}

        try:   # the graph while the row runs (a row that ended early ends the wait)
            graph = peer.wait_graph(lambda g: p2.poll() is not None or live(g), timeout=420)
            second_out = p2.communicate(timeout=480)[0]
            assert live(graph), second_out
        finally:
            if p2.poll() is None:
                p2.kill()
                p2.communicate(timeout=10)
        assert p2.returncode == 0, second_out
        after = peer.wait_graph(lambda g: not [e for e in g if e.node == "blightscout"], timeout=20)
    finally:
        sub.undeclare()
        tf = [peer.store.deserialize_cdr(pl, "tf2_msgs/msg/TFMessage") for k, pl in list(taps)
              if k.startswith(f"{DOMAIN}/tf/")]
        peer.close()
    (second_dir,) = list((tmp / "runs").glob("*-second"))
    return {"first": first, "second": second_dir, "killed": killed, "out": out, "second_out": second_out,
            "resumed_out": resumed.stdout if resumed is not None else None, "ros2_graph": graph,
            "ros2_after": after, "tf": tf}


def test_a_ros2_row_is_one_ros2_node_with_the_base_on_tf(visits):
    """--ros2: the whole row is one ROS 2 node publishing inspect's topics, gone when the row ends; /tf carries
    the base's odometry (odom -> base_link) at each stop the row journal committed, and map -> odom (the
    re-localization's correction) that puts the base at the origin of each stop's map (the inspection's frame)."""
    graph = visits["ros2_graph"]
    assert len([e for e in graph if e.kind == "NN" and e.node == "blightscout"]) == 1
    pubs = {e.topic: e for e in graph if e.kind == "MP" and e.node == "blightscout"}
    for t in LIVE_PUBS:
        assert pubs[t].dds_type == EXPECTED[t][0], t
    assert not [e for e in visits["ros2_after"] if e.node == "blightscout"]
    assert re.search(rf"^ros2: node /blightscout on ROS domain {DOMAIN}", visits["second_out"], re.M)
    base = [(t.transform.translation.x, t.transform.translation.y) for msg in visits["tf"] for t in msg.transforms
            if t.header.frame_id == "odom" and t.child_frame_id == "base_link"]
    arm = [t for msg in visits["tf"] for t in msg.transforms if t.child_frame_id == "link1"]
    assert base and arm, "no odom -> base_link or no arm joints on /tf"
    stops = [json.loads(x) for x in (visits["second"] / "row.jsonl").read_text().splitlines()]
    for r in (r for r in stops if r["event"] == "stop"):   # the base stood there for the whole inspection
        x, y = r["odom"][:2]
        assert min(math.hypot(bx - x, by - y) for bx, by in base) < 0.01, (r["tree_id"], r["odom"])
    from pipeline.row.frame import Pose2
    maps = [Pose2(t.transform.translation.x, t.transform.translation.y,
                  2.0 * math.atan2(t.transform.rotation.z, t.transform.rotation.w))
            for msg in visits["tf"] for t in msg.transforms if t.header.frame_id == "map" and t.child_frame_id == "odom"]
    assert maps, "no map -> odom on /tf"
    for r in (r for r in stops if r["event"] == "stop"):   # map<-odom @ odom<-base_link = the stop's origin
        at = [mo @ Pose2.from_list(r["odom"]) for mo in maps]
        assert min(math.hypot(p.x, p.y) + abs(p.yaw) for p in at) < 0.01, (r["tree_id"], r["odom"])


def test_the_row_says_what_it_is_doing(visits):
    """A first row does not look hung: the kernels' compile step once per row, a line before each tree's
    inspection (its stop, the odometry error) and one per view, though each tree runs with progress off."""
    for out in (visits["second_out"], visits["out"]):
        assert out.count("kernels: loading the map's and the robot's kernels") == 1, out
        assert re.search(r"^kernels (compiled|loaded from the cache) in \d+ s", out, re.M), out
    out = visits["second_out"]
    for tid in ("T01", "T02"):
        line = re.search(rf"^  inspecting {tid} at its stop x = -?\d+\.\d\d m, .*odometry was off by "
                         r"\d+\.\d cm; after re-localization \d+\.\d cm, SIMULATED truth\): 2 views", out, re.M)
        assert line, out
        views = re.findall(rf"^    {tid} view (\d)/2: \d+\.\d s, \d+ detections?$", out, re.M)
        assert views == ["1", "2"], out
        assert out.index(line.group(0)) < out.index(f"    {tid} view 1/2")
    if visits["killed"]:   # killed after tree 2's first committed view: its resume says so and goes on
        assert re.search(r"^    T01 view 2/2", visits["out"], re.M), visits["out"]
        res = visits["resumed_out"]
        assert "  inspecting T02 at its stop" in res and "resuming at its last committed view" in res, res
        t2 = json.loads((visits["first"] / "trees" / "T02" / "run.json").read_text())
        rest = [str(k + 1) for k in range(t2["segments"][-1]["first_viewpoint"], 2)]
        assert re.findall(r"^    T02 view (\d)/2", res, re.M) == rest, res
        assert "T01 view" not in res, res
        t1 = json.loads((visits["first"] / "trees" / "T01" / "run.json").read_text())
        assert ("  T01: its views were done before the stop; writing its outputs" in res) == \
            (len(t1["segments"]) == 2), res


def test_a_killed_row_resumes_at_the_tree_and_view_where_it_stopped(visits):
    first = visits["first"]
    st = json.loads((first / "run.json").read_text())
    assert st["state"] == "completed" and st["kind"] == "row"
    if visits["killed"]:
        assert [s["how"] for s in st["segments"]] == ["killed", "completed"]
        t1 = json.loads((first / "trees" / "T01" / "run.json").read_text())
        # tree 1's outputs are written behind tree 2's drive and views: committed before the kill (one segment),
        # or the resume wrote them (blightscout/app.py "loop_ended") and took no view of it again
        assert len(t1["segments"]) == 1 or [(s["first_viewpoint"], s["next_viewpoint"], s["how"])
                                             for s in t1["segments"][1:]] == [(2, 2, "completed")], t1["segments"]
        assert t1["state"] == "completed" and t1.get("loop_ended") is None
        t2 = json.loads((first / "trees" / "T02" / "run.json").read_text())
        assert t2["segments"][-1]["first_viewpoint"] >= 1, "tree 2 resumed after its committed views"
    journal = [json.loads(x) for x in (first / "trees" / "T02" / "views.jsonl").read_text().splitlines()]
    assert [j["viewpoint"] for j in journal] == [0, 1]
    stops = [json.loads(x) for x in (first / "row.jsonl").read_text().splitlines()]
    assert [r["tree_id"] for r in stops if r["event"] == "stop"] == ["T01", "T02"], "each stop driven once"


def test_outputs_agree_with_each_other_and_with_the_trees(visits):
    first = visits["first"]
    plan = tomllib.loads((first / "stops.toml").read_text())
    trunks = {t["id"]: t["x_m"] for t in plan["tree"]}
    trees = {r["tree_id"]: r for r in _rows(first / "trees.csv")}
    sym = _rows(first / "symptoms.csv")
    assert set(trees) == {"T01", "T02"} and all(r["state"] == "completed" and r["views"] == "2" for r in trees.values())
    assert all(r["stopped_by"] == "view_budget" and "view budget of 2" in r["stop_reason"] for r in trees.values())
    for tid, r in trees.items():
        mine = [s for s in sym if s["tree_id"] == tid]
        assert int(r["symptoms"]) == len(mine)
        assert int(r["cankers"]) == sum(s["class_name"] == "canker" for s in mine)
        assert int(r["shepherds_crooks"]) == sum(s["class_name"] == "shepherds_crook" for s in mine)
        assert (first / r["report"]).exists() and r["f1"] != "" and float(r["robot_s"]) > 0
        # the tree's own instance layer reported at least what the row has from that stop (merging only removes);
        # the paper's clusters beside them: clusters.csv from the trees' symptoms.csv, the same way
        own = [i for i in _rows(first / "trees" / tid / "instances.csv") if i["reported"] == "1"]
        assert sum(s["stop"] == tid for s in sym) <= len(own) and all(s["source"] == "instance" for s in sym)
        clus = _rows(first / "clusters.csv")
        assert sum(c["stop"] == tid for c in clus) <= len(_rows(first / "trees" / tid / "symptoms.csv"))
        assert all(c["source"] == "cluster" for c in clus) and r["f1_clusters"] != ""
    for s in sym:   # each symptom on its tree by the wood (pipeline/row/wood.py), else on the nearest trunk's
        x, y = float(s["x_m"]), float(s["y_m"])
        assert s["assigned_by"] in ("wood", "nearest trunk") and s["tree_id"] in trunks
        if s["assigned_by"] == "nearest trunk":
            assert s["tree_id"] == min(trunks, key=lambda t: math.hypot(x - trunks[t], y))
        assert s["simulated"] == "true" and float(s["along_row_m"]) == pytest.approx(x, abs=1e-3)
    # odometry drifted 5 % over the drive to tree 2; the trunk marker put it back within 2 cm (SIMULATED truth)
    t2 = trees["T02"]
    drive = float(plan["tree"][1]["x_m"]) - float(plan["tree"][0]["x_m"])
    assert float(t2["odom_error_m"]) > 0.02 * drive
    assert float(t2["relocalization_error_m"]) < 0.02
    feats = json.loads((first / "symptoms.json").read_text())["features"]
    assert len(feats) == len(sym)


def test_the_second_visit_compared_with_the_first(visits):
    a, b = _rows(visits["first"] / "symptoms.csv"), _rows(visits["second"] / "symptoms.csv")
    ch = _rows(visits["second"] / "changes.csv")
    n = {k: sum(c["status"] == k for c in ch) for k in ("new", "gone", "persisting")}
    assert n["persisting"] + n["gone"] == len(a) and n["persisting"] + n["new"] == len(b)
    assert f"{n['new']} new, {n['gone']} gone, {n['persisting']} persisting" in visits["second_out"]
    report = (visits["second"] / "report.html").read_text()
    assert "Since the earlier visit" in report and f"{n['new']} new" in report


PAGE = """(() => {
  const svgs = [...document.querySelectorAll('svg.view')];
  return {svgs: svgs.length, sizes: svgs.map(s => s.getBoundingClientRect().height),
          links: [...document.querySelectorAll('a')].map(a => a.getAttribute('href')),
          rows: document.querySelectorAll('#trees tr[data-tree]').length,
          summary: document.querySelector('#summary').innerText,
          scrollWidth: document.documentElement.scrollWidth, clientWidth: document.documentElement.clientWidth};
})()"""


@pytest.mark.skipif(find_chromium() is None, reason="no Chromium installed (CI installs Debian's)")
@pytest.mark.parametrize("width", [1280, 420])
def test_row_report_in_a_real_browser(visits, width, tmp_path):
    run = visits["second"]
    with Chromium() as browser:
        browser.open(run / "report.html", width)
        got = browser.evaluate(PAGE)
        browser.print_pdf(tmp_path / "row.pdf", (8.27, 11.69))
    assert got["svgs"] == 2 and all(h > 50 for h in got["sizes"]), got
    assert got["rows"] == 2 and got["summary"].strip(), got
    tree_links = [h for h in got["links"] if h.startswith("trees/")]
    assert {"trees/T01/report.html", "trees/T02/report.html"} <= set(tree_links)
    assert all((run / h).exists() for h in tree_links)
    assert got["scrollWidth"] <= got["clientWidth"], got
    assert (tmp_path / "row.pdf").read_bytes()[:4] == b"%PDF"
