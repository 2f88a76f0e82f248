"""The command line: tables, JSON with the documented keys, and one-line errors instead of tracebacks."""

from __future__ import annotations

import json
import shutil
import subprocess
import xml.etree.ElementTree as ET

import pytest
from typer.testing import CliRunner

from uamp.cli import app
from uamp.scenarios import env_config_for
from uamp.scenarios.build import generate_demand
from uamp.sumo_install import sumo_binary, sumo_environ

SMALL_ARGS = ["--length-m", "300", "--num-avs", "3"]


@pytest.fixture
def runner() -> CliRunner:
    return CliRunner()


@pytest.mark.parametrize("args, field", [
    (["scenario", "--lanes", "0"], "lanes=0"),
    (["scenario", "--lanes", "7"], "lanes=7"),
    (["scenario", "--density", "-5"], "--density=-5.0"),
    (["scenario", "--density", "fast"], "--density='fast'"),
    (["scenario", "--style-mix", "0.5,0.5,0.5"], "--style-mix=(0.5, 0.5, 0.5)"),
    (["scenario", "--style-mix", "calm"], "--style-mix='calm'"),
    (["scenario", "6lane"], "scenario='6lane'"),
    (["scenario", "--num-avs", "50", "--density", "low"], "--num-avs=50"),
    (["train", "--lr", "-1"], "--lr=-1.0"),
    (["bench", "env", "--episodes", "0"], "--episodes=0"),
    (["eval", "-m", "nope"], "unknown method 'nope'"),
    (["eval", "-m", "mvcm", "--episodes", "0"], "--episodes=0"),
    (["eval", "-m", "ippo"], "learning method"),
])
def test_bad_input_is_one_line_naming_the_field(runner, args, field, sumo_children):
    result = runner.invoke(app, args)
    assert result.exit_code == 2, result.output
    assert "error:" in result.output and field in result.output
    assert "Traceback" not in result.output
    assert sumo_children() == []


def test_scenario_json_describes_the_build(runner, tmp_path):
    out = tmp_path / "s.json"
    result = runner.invoke(app, ["scenario", "2lane", "--seed", "3", "--json", str(out),
                                 "--write-routes", str(tmp_path / "d.rou.xml")])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert data["lanes"] == 2 and data["density_vph"] == 1200.0 and data["num_avs"] == 10
    assert len(data["av_departures_s"]) == 10
    assert sum(data["hdv_styles"].values()) + 10 == data["vehicles"]
    assert (tmp_path / "d.rou.xml").read_text().count("<vehicle ") == data["vehicles"]


def test_the_routes_file_runs_in_sumo_on_its_own(runner, tmp_path, monkeypatch):
    """`--write-routes` writes a file plain SUMO runs beside the network alone: the scenario cache
    (its vtypes.add.xml) is deleted first, and every vehicle drives as the type the demand gave it."""
    cache = tmp_path / "cache"
    monkeypatch.setenv("UAMP_CACHE_DIR", str(cache))
    road = {"length_m": 300.0, "num_avs": 3, "warmup_s": 20.0, "av_window_s": 30.0, "max_episode_s": 40.0}
    routes, info_path = tmp_path / "by-hand" / "demand.rou.xml", tmp_path / "s.json"
    routes.parent.mkdir()
    result = runner.invoke(app, ["scenario", "2lane", "--seed", "4", "--write-routes", str(routes), "--json",
                                 str(info_path), *(f"--{k.replace('_', '-')}={v}" for k, v in road.items())])
    assert result.exit_code == 0, result.output
    info = json.loads(info_path.read_text())
    net = shutil.copy(info["net_file"], routes.parent / "highway.net.xml")
    shutil.rmtree(cache)
    assert info["run_routes"] == f"sumo -n {info['net_file']} -r {routes}"
    trips = routes.parent / "trips.xml"
    done = subprocess.run([sumo_binary("sumo"), "-n", str(net), "-r", str(routes), "--tripinfo-output", str(trips),
                           "--no-step-log", "true", "--seed", "0"], capture_output=True, text=True,
                          env=sumo_environ(), timeout=120)
    assert done.returncode == 0, done.stderr
    driven = {t.get("id"): t.get("vType") for t in ET.parse(trips).getroot().iter("tripinfo")}
    demand = generate_demand(env_config_for("2lane", road).scenario, 4)
    assert driven == {d.veh_id: d.vtype for d in demand} and len(driven) > 10


def test_eval_json_has_the_documented_keys_and_matches_the_table(runner, tmp_path):
    out = tmp_path / "e.json"
    result = runner.invoke(app, ["eval", "-m", "idm", "--episodes", "2", "--seed", "1", *SMALL_ARGS,
                                 "--json", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    for key in ("V_avg", "T_travel", "J_acc", "R_success", "Return", "Return_efficiency", "Return_collision",
                "collisions", "teleports", "episodes", "av_trips"):
        assert key in data, key
    assert data["episodes"] == 2 and data["av_trips"] == 6
    assert f"{data['V_avg']:.3f}" in result.output and "R_success" in result.output


def test_eval_json_has_causes_histograms_and_flags_of_the_reference_policies(runner, tmp_path):
    out = tmp_path / "e.json"
    result = runner.invoke(app, ["eval", "-m", "keep", "-m", "max-speed", "-m", "safe-follow", "-m", "mvcm",
                                 "--episodes", "2", *SMALL_ARGS, "--json", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert list(data["methods"]) == ["keep", "max-speed", "safe-follow", "mvcm"]
    for m, s in data["methods"].items():
        assert s["degenerate"] is None  # rule-based methods are never flagged
        assert list(s["collision_causes"]) == ["rear-end", "struck-from-behind", "own-lane-change", "cut-in"]
        assert sum(s["collision_causes"].values()) == s["collisions"]
        assert list(s["action_histogram"]) == ["keep", "accelerate", "decelerate", "left", "right"]
        assert sum(s["action_histogram"].values()) == s["decisions"] > 0
        assert s["action_histogram"]["left"] == s["action_histogram"]["right"] == 0  # none changes lane
        assert set(s["reference_match"]) == {"keep", "max-speed", "safe-follow"}
        assert all(0.0 <= v <= 1.0 for v in s["reference_match"].values())
        # each decision is also an entry in a trip's speeds: one per decision
        assert s["decisions"] >= s["av_trips"]
    for ref in ("keep", "max-speed", "safe-follow"):  # a reference matches itself in every decision
        assert data["methods"][ref]["reference_match"][ref] == 1.0
    assert data["methods"]["keep"]["action_histogram"]["keep"] == data["methods"]["keep"]["decisions"]
    assert data["methods"]["max-speed"]["action_histogram"]["decelerate"] == 0
    for text in ("collision causes", "rear-end", "cut-in", "action histogram", "degenerate", "Safe-follow"):
        assert text in result.output


def test_eval_several_methods_and_seeds_reports_intervals(runner, tmp_path):
    out = tmp_path / "e.json"
    result = runner.invoke(app, ["eval", "-m", "mvcm,idm", "--episodes", "1", "--seed", "0", "--seed", "1",
                                 *SMALL_ARGS, "--json", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    assert set(data["methods"]) == {"mvcm", "idm"}
    assert "±" in result.output
    for m in ("mvcm", "idm"):
        ci = data["methods"][m]["ci95_over_seeds"]["R_success"]
        assert ci["low"] <= ci["mean"] <= ci["high"]
        ret = data["methods"][m]["ci95_over_seeds"]["Return"]
        per_seed = [data["methods"][m]["per_seed"][s]["Return"] for s in ("0", "1")]
        assert ret["mean"] == pytest.approx(sum(per_seed) / 2) and ret["low"] < ret["mean"] < ret["high"]
        # the table's Return column: mean ± half-width over the two seeds (the terminal may wrap after ±)
        assert f"{ret['mean']:.2f} ±" in result.output
    assert "Return ↑" in result.output and "return per AV trip by reward term" in result.output


def test_python_dash_m_sees_every_command():
    """`python -m uamp.cli` (used by subprocess tests and scripts) registers all commands first."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-m", "uamp.cli", "bench", "--help"], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert all(cmd in out.stdout for cmd in ("env", "train", "learn"))
    top = subprocess.run([sys.executable, "-m", "uamp.cli", "--help"], capture_output=True, text=True, timeout=120)
    assert all(cmd in top.stdout for cmd in ("scenario", "eval", "train", "bench", "intent"))


def test_eval_crashes_follows_every_rear_end_crash_back(runner, tmp_path):
    out = tmp_path / "e.json"
    result = runner.invoke(app, ["eval", "-m", "max-speed", "--scenario", "3lane", "--episodes", "4", "--crashes",
                                 "--json", str(out)])
    assert result.exit_code == 0, result.output
    s = json.loads(out.read_text())["methods"]["max-speed"]
    assert s["collision_causes"]["rear-end"] > 0  # max-speed never brakes: it runs into slower traffic
    # every rear-end crash is judged once (each had a vehicle ahead to follow back)
    assert sum(s["rear_end_verdicts"].values()) == len(s["rear_end_approaches"]) == s["collision_causes"]["rear-end"]
    for a in s["rear_end_approaches"]:
        f = a["first_in_lane"]
        if f is not None:  # the need is the closing speed shed at 3 m/s^2, plus 2 m
            assert a["needed_gap_m"] == pytest.approx(max(f["ego_speed_mps"] - f["leader_speed_mps"], 0) ** 2 / 6 + 2)
    assert "rear-end crashes by verdict" in result.output
