"""Grids: idempotent cells, resume after a kill, the tidy tables, the Ray backend gives the same numbers."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import psutil
import pytest
from typer.testing import CliRunner

from uamp.cli import app
from uamp.config import ConfigError, build_env_config, to_dict
from uamp.experiments.grid import (Cell, cell_dir, compare_stores, key_digest, load_results, read_csv, run_grid,
                                   settings_text)
from uamp.experiments.studies import PROFILES, STUDIES
from uamp.experiments.studies import study as load_study
from uamp.scenarios import load_preset


def _cells(small):
    ov = dict(small)
    return [Cell.of("3lane", "mvcm", 0, ov, eval_episodes=1),
            Cell.of("3lane", "ippo", 0, ov, steps=200, episodes_per_iteration=1, eval_episodes=1,
                 ppo={"hidden": [16, 16], "epochs": 1}),
            Cell.of("3lane", "uamp", 1, ov, steps=200, episodes_per_iteration=1, eval_episodes=1,
                 ppo={"hidden": [16, 16], "epochs": 1})]


def test_every_study_and_profile_has_valid_scenarios_and_the_paper_methods():
    for st in STUDIES.values():
        for pr in PROFILES.values():
            cells = st.cells(pr)
            assert cells, st.name
            for c in cells:
                build_env_config(None, {**load_preset(c.scenario), **c.overrides})
                assert st.condition_of(c) in [label for label, _, _ in st.conditions]
    main = STUDIES["main"].cells(PROFILES["paper"])
    assert {c.method for c in main} == {"mvcm", "keep", "max-speed", "safe-follow", "rmappo", "ippo", "pdrl",
                                        "mappo-pis", "uamp"}
    assert {c.scenario for c in main} == {"2lane", "3lane", "4lane"}
    assert len(main) == 3 * (4 + 5 * 3)  # MVCM and the three reference policies have no training seeds
    # cells shared between studies have one key: the medium-density, 10-AV and balanced-style
    # UAMP cells are the main table's 3-lane one (the preset's own values)
    main_3lane_uamp = {c.key() for c in main if c.scenario == "3lane" and c.method == "uamp"}
    assert len(main_3lane_uamp) == 3
    # 3 seeds per condition, but 2 for the ones no other study shares (docs/design.md, "Compute"):
    # density Low, penetration 5 and 20 AVs, styles Cautious
    for name, label, count in (("density", "Medium", 2 + 3 + 3), ("penetration", "10 AVs", 2 + 3 + 2),
                               ("styles", "Medium", 2 + 3 + 3)):
        st = STUDIES[name]
        cells = [c for c in st.cells(PROFILES["paper"]) if c.method == "uamp"]
        assert {c.key() for c in cells if st.condition_of(c) == label} == main_3lane_uamp
        assert len({c.key() for c in cells}) == count


def test_a_finished_cell_is_skipped_and_the_tables_hold_every_episode(small, tmp_path):
    cells = _cells(small)
    report = run_grid(cells, tmp_path, workers=1)
    assert len(report.done) == 3 and not report.skipped
    stamps = {c.key(): (cell_dir(tmp_path, c) / "result.json").stat().st_mtime_ns for c in cells}
    again = run_grid(cells, tmp_path, workers=1)
    assert not again.done and len(again.skipped) == 3
    assert stamps == {c.key(): (cell_dir(tmp_path, c) / "result.json").stat().st_mtime_ns for c in cells}
    rows = read_csv(tmp_path / "cells.csv")
    assert sorted(r["method"] for r in rows) == ["ippo", "mvcm", "uamp"]
    assert {r["method"]: r["settings"] for r in rows} == {c.method: settings_text(c.settings()) for c in cells}
    assert all(0.0 <= float(r["R_success"]) <= 1.0 and r["key"] and r["sumo"] == "1.28.0" for r in rows)
    episodes = read_csv(tmp_path / "episodes.csv")
    assert len(episodes) == 3 and {e["eval_seed"] for e in episodes} == {str(cells[0].eval_seed)}
    learned = [r for r in load_results(tmp_path) if r["cell"]["method"] == "uamp"][0]
    assert learned["train"]["agent_steps"] >= 200 and learned["episodes"][0]["av_trips"] == 3
    assert (cell_dir(tmp_path, cells[2]) / "run" / "checkpoints" / "final.pt").is_file()
    # UAMP's cell keeps where its robustness gap sat, from its own training log; IPPO's has none
    from uamp.algos.ucvl import training_gap_summary
    from uamp.experiments.train import read_metrics
    assert learned["train"]["ucvl_gaps"] == training_gap_summary(read_metrics(cell_dir(tmp_path, cells[2]) / "run"))
    assert learned["train"]["ucvl_gaps"]["iterations"] >= 1
    assert [r for r in load_results(tmp_path) if r["cell"]["method"] == "ippo"][0]["train"]["ucvl_gaps"] is None
    # beside store format 1's keys, unchanged: the collision causes and what the policy did
    for r in load_results(tmp_path):
        assert set(r) == {"format", "version", "key", "cell", "key_data", "label", "versions", "train",
                          "train_wall_s", "eval_wall_s", "metrics", "episodes", "collision_causes", "behaviour",
                          "returns"}
        assert key_digest(r["key_data"]) == r["key"]  # what the key hashes, from which the tables tell the settings
        assert set(r["metrics"]) == {"V_avg", "T_travel", "J_acc", "R_success", "collisions", "teleports",
                                     "timeouts", "av_trips"}
        assert sum(r["collision_causes"].values()) == r["metrics"]["collisions"]
        b = r["behaviour"]
        assert sum(b["action_histogram"].values()) == b["decisions"] > 0
        assert set(b["reference_match"]) == {"keep", "max-speed", "safe-follow"}
        if r["cell"]["method"] == "mvcm":
            assert b["degenerate"] is None
        else:  # the flag is the best-matching reference at 90% or more, or none
            best = max(b["reference_match"], key=b["reference_match"].get)
            assert b["degenerate"] == (best if b["reference_match"][best] >= 0.9 else None)


SCRIPT = textwrap.dedent("""
    import json, sys
    from uamp.config import from_dict
    from uamp.experiments.grid import Cell, run_grid
    if __name__ == "__main__":
        cells = [from_dict(Cell, c) for c in json.loads(sys.argv[2])]
        r = run_grid(cells, sys.argv[1], workers=1, cells_at_once=int(sys.argv[3]) if len(sys.argv) > 3 else 1)
        print(json.dumps({"done": len(r.done), "skipped": len(r.skipped)}))
""")


def _grid_in_a_subprocess(small, tmp_path, *extra: str) -> tuple[subprocess.Popen, list[str], Path]:
    """:data:`SCRIPT` on the three cells of :func:`_cells` in a session of its own: (the process,
    its command to run again, its store); ``extra``: its cells_at_once."""
    script = tmp_path / "grid_script.py"
    script.write_text(SCRIPT)
    store = tmp_path / "store"
    command = [sys.executable, str(script), str(store), json.dumps([to_dict(c) for c in _cells(small)]), *extra]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    return proc, command, store


def test_a_killed_grid_resumes_where_it_stopped(small, tmp_path):
    proc, command, store = _grid_in_a_subprocess(small, tmp_path)
    deadline = time.time() + 120
    while time.time() < deadline and not list(store.glob("cells/*/result.json")):
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the whole group: the grid and its rollout workers
    proc.wait()
    finished = len(list(store.glob("cells/*/result.json")))
    assert 1 <= finished < 3
    out = subprocess.run(command, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    summary = json.loads(out.stdout.strip().splitlines()[-1])
    assert summary == {"done": 3 - finished, "skipped": finished}
    assert len(read_csv(store / "cells.csv")) == 3


def test_the_ray_backend_gives_the_same_numbers_as_local_processes(small, tmp_path):
    pytest.importorskip("ray")
    cells = _cells(small)[:2]
    run_grid(cells, tmp_path / "local", workers=1)
    report = run_grid(cells, tmp_path / "ray", workers=1, backend="ray")
    assert len(report.done) == 2 and not report.failed
    local = {r["key"]: r for r in load_results(tmp_path / "local")}
    remote = {r["key"]: r for r in load_results(tmp_path / "ray")}
    assert local.keys() == remote.keys() and len(local) == 2
    for key in local:
        assert local[key]["episodes"] == remote[key]["episodes"]
        assert local[key]["metrics"] == remote[key]["metrics"]


def test_the_ray_backend_leaves_a_cell_held_by_a_live_grid_to_it(small, tmp_path):
    pytest.importorskip("ray")
    cell = _cells(small)[0]
    lock = cell_dir(tmp_path, cell) / "lock"
    lock.parent.mkdir(parents=True)
    lock.write_text(str(os.getppid()))  # a live process: another grid running the cell
    statuses = []
    report = run_grid([cell], tmp_path, workers=1, backend="ray", on_cell=lambda c, status: statuses.append(status))
    assert not report.done and not report.failed
    assert len(report.busy) == 1 and f"is being run by process {os.getppid()}" in report.busy[0][1]
    assert statuses == [f"skipped: {report.busy[0][1]}"] and not (lock.parent / "result.json").exists()


WITHOUT_RAY = textwrap.dedent("""
    import sys
    sys.modules["ray"] = None  # as if Ray were not installed: every `import ray` raises ImportError
    import uamp
    from uamp.cli import app
    app(sys.argv[1:], prog_name="uamp")
""")


def test_without_ray_the_ray_backend_says_how_to_install_it_and_the_local_one_runs(tmp_path):
    script = tmp_path / "without_ray.py"
    script.write_text(WITHOUT_RAY)
    env = dict(os.environ, UAMP_CACHE_DIR=str(tmp_path / "cache"), COLUMNS="200")
    out = subprocess.run([sys.executable, str(script), "grid", "run", "main", "--backend", "ray", "--store",
                          str(tmp_path / "ray")], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip().splitlines() == [
        "error: the ray backend needs Ray, which is not installed: pip install 'uamp[ray]'"]
    assert not (tmp_path / "ray").exists()  # refused before anything ran
    study = tmp_path / "keep.yaml"
    study.write_text("name: keep-only\ntitle: keep\nconditions:\n  - {label: 3-Lane, preset: 3lane}\nmethods: [keep]\n")
    out = subprocess.run([sys.executable, str(script), "grid", "run", str(study), "--profile", "smoke", "--store",
                          str(tmp_path / "local")], capture_output=True, text=True, env=env, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    (result,) = load_results(tmp_path / "local")
    # the smoke profile: 2 held-out episodes of 3 AVs each
    assert result["cell"]["method"] == "keep" and result["metrics"]["av_trips"] == 2 * 3


@pytest.mark.parametrize("args, message", [
    (["grid", "run", "nosuch"], "invalid study='nosuch': one of main, ablation"),
    (["grid", "run", "main", "--profile", "huge"], "invalid --profile='huge': one of smoke, demo, paper"),
    (["grid", "run", "main", "--backend", "slurm"], "invalid --backend='slurm': local or ray"),
    (["grid", "run", "main", "--address", "x:1"], "only with --backend ray"),
])
def test_bad_grid_input_is_refused_before_anything_runs(tmp_path, args, message):
    result = CliRunner().invoke(app, [*args, "--store", str(tmp_path / "s")])
    assert result.exit_code == 2, result.output
    assert message in " ".join(result.output.split())
    assert not (tmp_path / "s").exists()


def test_a_failing_cell_is_reported_and_the_others_run(small, tmp_path):
    bad = Cell.of("3lane", "idm", 0, dict(small), eval_episodes=0)  # fails when it evaluates
    good = _cells(small)[0]
    report = run_grid([bad, good], tmp_path, workers=1)
    assert [c.key() for c in report.done] == [good.key()]
    assert len(report.failed) == 1 and "invalid episodes=0" in report.failed[0][1]
    assert not (cell_dir(tmp_path, bad) / "result.json").exists() and not (cell_dir(tmp_path, bad) / "lock").exists()
    assert len(read_csv(tmp_path / "cells.csv")) == 1


def test_cells_run_seed_major_so_a_stopped_grid_has_every_method_at_its_seeds(tmp_path, monkeypatch):
    import uamp.experiments.grid as grid

    ran: list[tuple[str, int]] = []
    monkeypatch.setattr(grid, "run_cell", lambda cell, store, workers, **_: ran.append(
        (cell["train"]["method"], cell["train"]["seed"])))
    cells = [Cell.of("3lane", m, s) for m in ("ippo", "rmappo") for s in (0, 1, 2)] + [Cell.of("3lane", "mvcm", 0)]
    run_grid(cells, tmp_path, workers=1)
    assert ran == [("ippo", 0), ("rmappo", 0), ("mvcm", 0), ("ippo", 1), ("rmappo", 1), ("ippo", 2), ("rmappo", 2)]


def test_a_grid_leaves_a_cell_another_grid_is_running_and_does_not_fail(tmp_path):
    """Two grids on one store run two cells at once: each leaves the other's cell to it."""
    study = tmp_path / "one.yaml"
    study.write_text("name: one\ntitle: One\nconditions:\n  - {label: A, preset: 3lane}\nmethods: [mvcm]\n")
    (cell,) = load_study(str(study)).cells(PROFILES["smoke"])
    lock = cell_dir(tmp_path / "s", cell) / "lock"
    lock.parent.mkdir(parents=True)
    lock.write_text(str(os.getppid()))  # a live process holds it
    result = CliRunner().invoke(app, ["grid", "run", str(study), "--store", str(tmp_path / "s"), "--workers", "1"])
    text = " ".join(result.output.split())
    assert result.exit_code == 0, result.output
    assert "0 cells run" in text and "1 left to another grid running them, 0 failed" in text
    assert not (cell_dir(tmp_path / "s", cell) / "result.json").exists() and lock.read_text() == str(os.getppid())


def _below(pid: int) -> list[tuple[psutil.Process, int]]:
    """The live processes below ``pid``, each with its parent's pid; one that ends while they are
    looked at (a rollout worker at the end of its cell) is left out."""
    try:
        procs = psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    found = []
    for p in procs:
        try:
            found.append((p, p.ppid()))
        except psutil.NoSuchProcess:
            pass
    return found


def test_cells_at_once_run_side_by_side_with_the_numbers_of_a_grid_running_them_in_turn(small, tmp_path):
    """Two lanes: a second cell starts before the first ends, and every result equals the serial grid's."""
    cells = _cells(small)
    serial = run_grid(cells, tmp_path / "serial", workers=1)
    events: list[tuple[str, str]] = []
    report = run_grid(cells, tmp_path / "lanes", workers=1, cells_at_once=2,
                      on_start=lambda c: events.append(("start", c.key())),
                      on_cell=lambda c, status: events.append((status, c.key())))
    assert len(serial.done) == len(report.done) == 3 and not report.failed
    running, most = set(), 0
    for what, key in events:
        running = running | {key} if what == "start" else running - {key}
        most = max(most, len(running))
    assert most == 2  # two cells were running at one time, never three
    assert [w for w, _ in events].count("done") == 3
    cmp = compare_stores(tmp_path / "serial", tmp_path / "lanes")
    assert cmp.identical and len(cmp.same) == 3
    assert len(read_csv(tmp_path / "lanes" / "cells.csv")) == 3


def test_a_lane_that_dies_fails_its_cell_the_other_lane_goes_on_and_its_workers_die_with_it(small, tmp_path):
    cells = _cells(small)[1:]  # two learned cells, one per lane
    started: list[str] = []
    orphans: list[psutil.Process] = []

    def on_episode(c, _steps):
        # Once each lane runs a cell and one has sent an episode, kill a lane whose pool is up.
        lanes = [p for p in mp.active_children() if p.name.startswith("uamp-grid-lane-")]
        if len(started) == 2 and not orphans:
            lane = next(p for p in lanes if _below(p.pid))
            orphans.extend(p for p, _ in _below(lane.pid))
            os.kill(lane.pid, signal.SIGKILL)

    report = run_grid(cells, tmp_path, workers=1, cells_at_once=2, on_start=lambda c: started.append(c.key()),
                      on_episode=on_episode)
    assert len(report.done) == 1 and len(report.failed) == 1
    assert report.failed[0][1] == "LaneDied: the process running it ended with exit code -9"
    assert orphans  # the lane had started its pool's worker
    _, alive = psutil.wait_procs(orphans, timeout=10)
    assert not alive
    assert len(read_csv(tmp_path / "cells.csv")) == 1


def test_a_grid_killed_while_its_lanes_run_leaves_no_process_behind_and_resumes(small, tmp_path):
    """SIGKILL the grid's process alone (not its group): its lanes and their workers end with it."""
    proc, command, store = _grid_in_a_subprocess(small, tmp_path, "2")
    deadline = time.time() + 120
    below: list[tuple[psutil.Process, int]] = []
    # until a cell is done and a lane's rollout worker runs (a process below a lane)
    while time.time() < deadline and proc.poll() is None and not (list(store.glob("cells/*/result.json"))
                                                                  and any(ppid != proc.pid for _, ppid in below)):
        time.sleep(0.05)
        below = _below(proc.pid)
    assert any(ppid != proc.pid for _, ppid in below)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    _, alive = psutil.wait_procs([p for p, _ in below], timeout=15)
    assert not alive, [p.pid for p in alive]
    finished = len(list(store.glob("cells/*/result.json")))
    out = subprocess.run(command, capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stderr[-2000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == {"done": 3 - finished, "skipped": finished}


def test_a_grid_reuses_the_finished_cells_of_another_store_and_runs_only_the_rest(tmp_path, monkeypatch):
    import uamp.experiments.grid as grid

    study = tmp_path / "two.yaml"
    study.write_text("name: two\ntitle: Two\nconditions:\n  - {label: A, preset: 3lane}\nmethods: [keep, max-speed]\n")
    a, b = tmp_path / "a", tmp_path / "b"
    one = tmp_path / "one.yaml"
    one.write_text("name: one\ntitle: One\nconditions:\n  - {label: A, preset: 3lane}\nmethods: [keep]\n")
    assert CliRunner().invoke(app, ["grid", "run", str(one), "--store", str(a)]).exit_code == 0
    (keep,) = load_study(str(one)).cells(PROFILES["smoke"])
    ran: list[str] = []
    real = grid.run_cell
    monkeypatch.setattr(grid, "run_cell", lambda cell, *args, **kw: (ran.append(cell["train"]["method"]),
                                                                      real(cell, *args, **kw))[1])
    result = CliRunner().invoke(app, ["grid", "run", str(study), "--store", str(b), "--reuse", str(a)])
    text = " ".join(result.output.split())
    assert result.exit_code == 0, result.output
    assert f"1 finished cells copied from {a}" in text and "1 cells run, 1 skipped" in text
    assert ran == ["max-speed"]  # keep came from the other store
    assert (cell_dir(b, keep) / "result.json").read_bytes() == (cell_dir(a, keep) / "result.json").read_bytes()
    assert sorted(r["method"] for r in read_csv(b / "cells.csv")) == ["keep", "max-speed"]


def test_only_a_readable_result_is_copied_and_a_store_never_from_itself(tmp_path):
    from uamp.experiments.grid import copy_done_cells

    cell = Cell.of("3lane", "keep", 0)
    bad = cell_dir(tmp_path / "a", cell) / "result.json"
    bad.parent.mkdir(parents=True)
    bad.write_text('{"format": "uamp-grid-cell"')  # truncated
    assert copy_done_cells([cell], tmp_path / "b", [tmp_path / "a", tmp_path / "b"]) == []
    assert not (cell_dir(tmp_path / "b", cell) / "result.json").exists()


def test_ctrl_c_stops_a_grid_and_its_lanes_with_one_line_and_no_traceback(tmp_path, sigint_default):
    """SIGINT to the whole process group, as a terminal sends it: `interrupted`, exit 130, nothing left."""
    study = tmp_path / "two.yaml"
    study.write_text("name: two\ntitle: Two\nconditions:\n  - {label: A, preset: 3lane}\nmethods: [ippo, rmappo]\n")
    env = dict(os.environ, UAMP_CACHE_DIR=str(tmp_path / "cache"), COLUMNS="200")
    proc = subprocess.Popen([sys.executable, "-m", "uamp.cli", "grid", "run", str(study), "--store",
                             str(tmp_path / "s"), "--workers", "1", "--cells-at-once", "2"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, start_new_session=True, preexec_fn=sigint_default)
    deadline = time.time() + 120
    below: list[tuple[psutil.Process, int]] = []
    while time.time() < deadline and proc.poll() is None and sum(ppid != proc.pid for _, ppid in below) < 2:
        time.sleep(0.1)  # until both lanes run a rollout worker
        below = _below(proc.pid)
    assert sum(ppid != proc.pid for _, ppid in below) >= 2
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err[-2000:]
    assert err.strip().splitlines()[-1] == "interrupted" and "Traceback" not in err
    _, alive = psutil.wait_procs([p for p, _ in below], timeout=15)
    assert not alive


def test_cells_at_once_is_checked_and_only_for_the_local_backend(tmp_path):
    with pytest.raises(ConfigError, match="invalid cells_at_once=0: 1 to 64"):
        run_grid([], tmp_path / "a", cells_at_once=0)
    result = CliRunner().invoke(app, ["grid", "run", "main", "--backend", "ray", "--cells-at-once", "2",
                                      "--store", str(tmp_path / "s")])
    assert result.exit_code == 2
    assert "invalid --cells-at-once=2: 1 with --backend ray" in " ".join(result.output.split())
    assert not (tmp_path / "s").exists()


def test_a_cell_held_by_a_live_grid_is_not_run_twice_and_a_stale_lock_is_taken_over(small, tmp_path):
    cell = _cells(small)[0]
    lock = cell_dir(tmp_path, cell) / "lock"
    lock.parent.mkdir(parents=True)
    lock.write_text(str(os.getppid()))  # a live process
    report = run_grid([cell], tmp_path, workers=1)
    assert not report.done and not report.failed and "is being run by process" in report.busy[0][1]
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    lock.write_text(str(dead.pid))  # its grid was killed
    report = run_grid([cell], tmp_path, workers=1)
    assert len(report.done) == 1 and not lock.exists()


def test_status_lists_every_cell_and_report_needs_a_store(tmp_path):
    result = CliRunner().invoke(app, ["grid", "status", "ablation", "--store", str(tmp_path)])
    assert result.exit_code == 0, result.output
    # smoke: one seed per row; the labels keep their conditions (not eaten as markup)
    assert result.output.count("3lane[num_avs=3]/") == 3 and " no " in result.output
    result = CliRunner().invoke(app, ["report", "main", "--store", str(tmp_path / "none")])
    assert result.exit_code == 2 and "a results store with finished cells" in " ".join(result.output.split())
    assert not (tmp_path / "none").exists()


def test_a_curve_has_flattened_when_its_last_third_matches_the_third_before():
    from uamp.experiments.grid import flattened, flattening_means

    def pts(ys):
        return [{"agent_steps": 1000 * (i + 1), "eval_success": y} for i, y in enumerate(ys)]
    # nine points, thirds of three: 0.91 before, 0.92 last (within 0.02)
    assert flattened(pts([0.5, 0.6, 0.7, 0.9, 0.91, 0.92, 0.92, 0.91, 0.93])) is True
    # 0.88 before, 0.91 last: still rising by more than 0.02
    assert flattened(pts([0.5, 0.6, 0.7, 0.87, 0.88, 0.89, 0.9, 0.91, 0.92])) is False
    # ten points: thirds of three, the first point left out (0.9 before, 0.91 last)
    assert flattening_means(pts([0.1, 0.5, 0.6, 0.7, 0.9, 0.9, 0.9, 0.91, 0.91, 0.91])) == pytest.approx((0.9, 0.91))
    # eight real points are too few to tell (a None point is no point)
    assert flattened(pts([0.9, 0.9, 0.9, 0.9, None, 0.9, 0.9, 0.9, 0.9])) is None


def test_compare_tells_identical_stores_from_ones_whose_numbers_differ(small, tmp_path):
    import shutil

    cells = [Cell.of("3lane", "mvcm", 0, dict(small), eval_episodes=2),
             Cell.of("3lane", "idm", 0, dict(small), eval_episodes=1)]
    run_grid(cells, tmp_path / "a", workers=1)
    run_grid(cells, tmp_path / "b", workers=1)  # a second run of the same cells: deterministic
    runner = CliRunner()
    result = runner.invoke(app, ["grid", "compare", str(tmp_path / "a"), str(tmp_path / "b"),
                                 "--json", str(tmp_path / "cmp.json")])
    assert result.exit_code == 0, result.output
    assert json.loads((tmp_path / "cmp.json").read_text())["identical"] is True
    assert "2 identical, 0 different" in " ".join(result.output.split())
    # one episode's speed changed in the last digit, one cell missing: both are found
    shutil.copytree(tmp_path / "b", tmp_path / "c")
    path = cell_dir(tmp_path / "c", cells[0]) / "result.json"
    data = json.loads(path.read_text())
    data["episodes"][1]["V_avg"] += 1e-12
    path.write_text(json.dumps(data))
    shutil.rmtree(cell_dir(tmp_path / "c", cells[1]))
    result = runner.invoke(app, ["grid", "compare", str(tmp_path / "a"), str(tmp_path / "c"),
                                 "--json", str(tmp_path / "cmp.json")])
    assert result.exit_code == 1
    out = json.loads((tmp_path / "cmp.json").read_text())
    assert out["different"] == [{"cell": cells[0].label(), "parts": ["episodes"]}]
    assert out["only_a"] == [cells[1].label()] and out["same"] == [] and out["identical"] is False
    # the return is compared where both stores record it, and only there (a store written before it has none)
    shutil.copytree(tmp_path / "b", tmp_path / "d")
    path = cell_dir(tmp_path / "d", cells[0]) / "result.json"
    data = json.loads(path.read_text())
    data["returns"]["episodes"][0]["Return"] += 1e-12
    path.write_text(json.dumps(data))
    assert compare_stores(tmp_path / "a", tmp_path / "d").different == [(cells[0].label(), ["returns"])]
    del data["returns"]
    path.write_text(json.dumps(data))
    assert compare_stores(tmp_path / "a", tmp_path / "d").identical
    # a subset check needs at least one cell in common; an empty store is no evidence
    (tmp_path / "empty" / "cells").mkdir(parents=True)
    result = runner.invoke(app, ["grid", "compare", str(tmp_path / "a"), str(tmp_path / "empty"), "--subset"])
    assert result.exit_code == 1 and "nothing was compared" in result.output
    result = runner.invoke(app, ["grid", "compare", str(tmp_path / "a"), str(tmp_path / "b"), "--subset"])
    assert result.exit_code == 0


def test_cells_that_differ_in_any_result_setting_have_different_keys():
    import dataclasses as dc

    from uamp.experiments.train import TrainConfig

    base = Cell.of("3lane", "uamp", 0, {"length_m": 300.0}, steps=1_500)
    variants = [dc.replace(base, eval_episodes=4), dc.replace(base, eval_seed=base.eval_seed + 1),
                dc.replace(base, train=dc.replace(base.train, eval_episodes=20)),
                dc.replace(base, train=dc.replace(base.train, eval_every=3)),
                dc.replace(base, train=dc.replace(base.train, predictor="p.pt")),
                dc.replace(base, train=dc.replace(base.train, until_flat=True)),
                dc.replace(base, train=dc.replace(base.train, seed=1)),
                dc.replace(base, train=dc.replace(base.train, total_steps=3_000)),
                dc.replace(base, train=dc.replace(base.train, episodes_per_iteration=base.train.episodes_per_iteration + 1)),
                dc.replace(base, train=dc.replace(base.train, ppo=dc.replace(base.train.ppo, lr=1e-3)))]
    keys = [c.key() for c in (base, *variants)]
    assert len(set(keys)) == len(keys)
    # settings that only say how a cell runs leave its key alone
    assert dc.replace(base, train=dc.replace(base.train, workers=2, hang_timeout_s=9.0)).key() == base.key()
    assert {f.name for f in dc.fields(TrainConfig)} <= {"method", "scenario", "overrides", "seed", "total_steps",
                                                          "episodes_per_iteration", "ppo", "eval_every",
                                                          "eval_episodes", "predictor", "until_flat", "workers",
                                                          "hang_timeout_s"}


def test_ucvl_settings_key_the_cells_they_shape_and_no_others():
    wave1 = {"ucvl_support": "samples", "ucvl_crashes": False}
    for method in ("rmappo", "ippo", "pdrl", "mappo-pis", "uamp-no-ucvl"):  # no counterfactual target
        assert Cell.of("3lane", method, 0).key() == Cell.of("3lane", method, 0, ppo=wave1).key() \
            == Cell.of("3lane", method, 0, ppo={"ucvl_horizon_s": 3.0}).key(), method
    for method in ("uamp", "uamp-no-intent"):
        keys = {Cell.of("3lane", method, 0, ppo=p).key()
                for p in ({}, wave1, {**wave1, "ucvl_crashes": True}, {"ucvl_horizon_s": 3.0})}
        assert len(keys) == 4, method


def test_the_version_of_fs_lane_change_model_keys_the_cells_whose_counterfactuals_use_it(monkeypatch):
    import uamp.experiments.grid as grid

    cells = {"uamp": Cell.of("3lane", "uamp", 0), "uamp-no-intent": Cell.of("3lane", "uamp-no-intent", 0),
             "rmappo": Cell.of("3lane", "rmappo", 0), "uamp-no-ucvl": Cell.of("3lane", "uamp-no-ucvl", 0),
             "freeflow uamp": Cell.of("3lane-freeflow", "uamp", 0),  # instantaneous lane changes
             "instant uamp": Cell.of("3lane", "uamp", 0, {"lane_change_duration_s": 0.0})}
    before = {name: c.key() for name, c in cells.items()}
    monkeypatch.setattr(grid, "LANE_CHANGE_MODEL", grid.LANE_CHANGE_MODEL + 1)
    after = {name: c.key() for name, c in cells.items()}
    assert {name for name in cells if before[name] != after[name]} == {"uamp", "uamp-no-intent"}


def _store_result(store: Path, cell: Cell, *, key_data: bool = True) -> None:
    """A finished cell's ``result.json`` with made-up numbers and two evaluated episodes, as
    :func:`run_cell` writes it (``key_data=False``: as results were written before they held it)."""
    from uamp.experiments.grid import KEY_DATA, METRICS, RESULT_METRICS

    episode = {"V_avg": 10.0, "T_travel": 30.0, "J_acc": 0.5, "R_success": 1.0, "av_trips": 3, "collisions": 0,
               "teleports": 0, "timeouts": 0, "not_departed": 0}
    result = {"format": "uamp-grid-cell", "version": 1, "key": cell.key(), "cell": cell.record(),
              **({KEY_DATA: cell.key_data()} if key_data else {}), "label": cell.label(), "versions": {},
              "train": {}, "train_wall_s": 0.0, "metrics": {k: episode.get(k, 0) for k in (*METRICS, *RESULT_METRICS)},
              "episodes": [{"episode": i, "eval_seed": cell.eval_seed + i, **episode} for i in range(2)]}
    path = cell_dir(store, cell) / "result.json"
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps(result))


def _settings_by_key(store: Path) -> tuple[dict[str, str], dict[str, list[str]]]:
    """(key -> its settings in cells.csv, key -> the settings of each of its rows in episodes.csv)."""
    episodes: dict[str, list[str]] = {}
    for row in read_csv(store / "episodes.csv"):
        episodes.setdefault(row["key"], []).append(row["settings"])
    return {row["key"]: row["settings"] for row in read_csv(store / "cells.csv")}, episodes


def test_cells_that_differ_only_in_a_ppo_setting_differ_in_the_settings_column_by_it(tmp_path):
    from uamp.experiments.grid import write_tables

    # 3-lane UAMP seed 0 at 300k: at the defaults; and twice with 5 AVs and the paper profile's held-out
    # checks during training, the second with the centred UCVL target
    default = Cell.of("3lane", "uamp", 0, steps=300_000)
    variant = Cell.of("3lane", "uamp", 0, {"num_avs": 5}, steps=300_000, curve=(20, 20))
    centred = Cell.of("3lane", "uamp", 0, {"num_avs": 5}, steps=300_000, curve=(20, 20),
                      ppo={"ucvl_target": "centred"})
    for c in (default, variant, centred):
        _store_result(tmp_path, c)
    write_tables(tmp_path)
    cells, episodes = _settings_by_key(tmp_path)
    assert cells == {default.key(): "",
                     variant.key(): "env.scenario.num_avs=5; train.eval_episodes=20; train.eval_every=20",
                     centred.key(): "env.scenario.num_avs=5; ppo.ucvl_target=centred; train.eval_episodes=20; "
                                    "train.eval_every=20"}
    assert episodes == {key: [text, text] for key, text in cells.items()}
    # the rows of the two cells differ in their key and settings, in nothing else
    rows = {row["key"]: row for row in read_csv(tmp_path / "cells.csv")}
    assert [k for k in rows[variant.key()] if rows[variant.key()][k] != rows[centred.key()][k]] == ["key", "settings"]
    assert list(rows[default.key()])[:3] == ["key", "settings", "scenario"]


def test_a_result_stored_before_results_held_their_key_data_gets_its_settings_from_a_cell_of_its_key(tmp_path):
    from uamp.experiments.grid import UNVERIFIED, write_tables

    centred = Cell.of("3lane", "uamp", 0, {"num_avs": 5}, steps=300_000, curve=(20, 20),
                      ppo={"ucvl_target": "centred"})
    mvcm = Cell.of("3lane", "mvcm", 0, {"num_avs": 5})
    for c in (centred, mvcm):
        _store_result(tmp_path, c, key_data=False)
    # the cell of its key, given (as `uamp grid run` and `uamp grid tables` give the studies' cells)
    write_tables(tmp_path, {centred.key(): centred})
    cells, _ = _settings_by_key(tmp_path)
    assert cells == {centred.key(): "env.scenario.num_avs=5; ppo.ucvl_target=centred; train.eval_episodes=20; "
                                    "train.eval_every=20",
                     mvcm.key(): "env.scenario.num_avs=5"}  # its record gives its key: the record holds it all
    # without it, the record lacks the held-out checks during training: it does not give the key
    write_tables(tmp_path)
    assert _settings_by_key(tmp_path)[0][centred.key()] == \
        f"{UNVERIFIED}; env.scenario.num_avs=5; ppo.ucvl_target=centred"


def test_built_in_cells_of_the_same_columns_and_settings_are_one_cell():
    """The settings column tells apart every two cells the other columns do not: it is made of the
    key's own data, so a setting that changes the key shows."""
    from uamp.experiments.grid import settings_text
    from uamp.experiments.studies import known_cells

    seen: dict[tuple, str] = {}
    for key, c in known_cells().items():
        columns = (c.scenario, c.method, c.seed if c.learned else 0, c.steps if c.learned else 0, c.eval_episodes,
                   c.eval_seed, settings_text(c.settings()))
        assert seen.setdefault(columns, key) == key, columns
    assert len(seen) == len(known_cells()) > 500


def test_grid_tables_rewrites_a_stores_tables_from_its_results_naming_the_settings_it_cannot_verify(tmp_path):
    study = tmp_path / "checks.yaml"
    study.write_text("name: checks\ntitle: Checks\nconditions:\n  - {label: A, preset: 3lane, overrides: {num_avs: 5}}"
                     "\nmethods: [uamp]\ncurve: {smoke: {every: 20, episodes: 20}}\n")
    (cell,) = load_study(str(study)).cells(PROFILES["smoke"])
    store = tmp_path / "s"
    _store_result(store, cell, key_data=False)  # its record lacks the held-out checks: it gives no key
    runner = CliRunner()
    result = runner.invoke(app, ["grid", "tables", "--store", str(store)])
    assert result.exit_code == 0, result.output
    text = " ".join(result.output.split())
    assert "1 cells:" in text and "1 cells' settings unverified" in text
    assert _settings_by_key(store)[0][cell.key()].startswith("unverified; ")
    (store / "cells.csv").unlink()
    result = runner.invoke(app, ["grid", "tables", str(study), "--store", str(store)])
    assert result.exit_code == 0 and "unverified" not in result.output, result.output
    assert _settings_by_key(store)[0] == {cell.key(): settings_text(cell.settings())}
    assert "train.eval_every=20" in settings_text(cell.settings())
    assert not (cell_dir(store, cell) / "run").exists()  # nothing ran
    result = runner.invoke(app, ["grid", "tables", "--store", str(tmp_path / "none")])
    assert result.exit_code == 2 and "a results store" in result.output
