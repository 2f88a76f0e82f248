"""bench env reports the documented figures (speed targets live in the command, not in tests); bench learn
summarises its grid correctly (checked against the store's own rows) and resumes without training again."""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import re
from collections import defaultdict
from pathlib import Path

import numpy as np
import psutil
import pytest
from typer.testing import CliRunner

from uamp.algos.ppo import PPOConfig
from uamp.cli import app
from uamp.config import ConfigError, build_env_config
from uamp.experiments.bench import LEARN_EVAL_SEED, LearnBench, bench_env, learn_cells, summarize_learn
from uamp.experiments.grid import EPISODE_COLUMNS, cell_dir, write_tables
from uamp.experiments.studies import STUDIES
from uamp.experiments.train import TrainConfig
from uamp.metrics import bootstrap_ci95
from uamp.scenarios import load_preset


def test_bench_env_reports_rates_and_their_ratio(small):
    cfg = build_env_config(None, {**load_preset("3lane"), **small})
    result = bench_env(cfg, episodes=1, repeats=1)
    for key in ("decisions_per_s", "bare_decisions_per_s", "ratio", "num_avs", "scenario"):
        assert key in result
    assert result["num_avs"] == 3 and result["decisions"] > 10
    assert result["decisions_per_s"] > 0 and result["bare_decisions_per_s"] > 0
    assert result["ratio"] == pytest.approx(result["decisions_per_s"] / result["bare_decisions_per_s"])
    assert 0.0 < result["mean_active_avs"] <= 3.0
    assert result["cpu_ratio"] == pytest.approx(min(result["bare_cpu_seconds"]) / min(result["env_cpu_seconds"]))
    assert 0.0 < result["cpu_ratio"] < 1.5


def test_env_phases_add_up_to_the_env_and_see_every_phase(small, monkeypatch):
    """Each phase's time is its own (a phase's callees are theirs), so the phases add up to the time
    of reset and step; every phase is seen; and the wrapped methods are restored afterwards."""
    from uamp.env.highway_env import HighwayEnv
    from uamp.experiments import env_phases as P
    from uamp.sim.highway import HighwaySim

    cfg = build_env_config(None, {**load_preset("3lane"), **small})
    ticks = iter(range(10**9))
    monkeypatch.setattr(P.time, "process_time", lambda: float(next(ticks)))  # every reading one second on
    before = {m: HighwaySim.__dict__[m] for m in ("advance", "snapshot", "warm_up")}
    step, reset = HighwayEnv.__dict__["step"], HighwayEnv.__dict__["reset"]
    result = P.env_phases(cfg, episodes=1, seed=3)
    per = result["ms_per_decision"]
    assert set(per) == {"sumo_start", "warm_up", "sumo_steps", "snapshot", "observe", "intent_labels", "rest"}
    assert all(v > 0 for v in per.values()), per
    assert result["total_ms_per_decision"] == pytest.approx(sum(per.values()))
    # With a clock that moves one second a reading, a call with nothing timed inside it takes 1 s, and
    # one around a single such call takes 3 s, of which 2 are its own: observe computes the intent
    # labels once a call, and both run once a step and once a reset.
    calls_per_decision = (result["decisions"] + 1) / result["decisions"]
    assert per["snapshot"] == pytest.approx(1e3 * calls_per_decision)
    assert per["intent_labels"] == pytest.approx(1e3 * calls_per_decision)
    assert per["observe"] == pytest.approx(2e3 * calls_per_decision)
    assert {m: HighwaySim.__dict__[m] for m in before} == before
    assert HighwayEnv.__dict__["step"] is step and HighwayEnv.__dict__["reset"] is reset


def test_bench_env_refuses_traci(small):
    cfg = build_env_config(None, {**load_preset("3lane"), **small, "backend": "traci"})
    with pytest.raises(ValueError, match="libsumo"):
        bench_env(cfg, episodes=1, repeats=1)


def test_bench_inference_times_predictor_and_policy_beside_the_simulation(small):
    from uamp.experiments.bench import bench_inference

    cfg = build_env_config(None, {**load_preset("3lane"), **small})
    result = bench_inference(cfg, episodes=1, repeats=2)
    assert result["num_avs"] == 3 and result["decisions_timed"] >= 1
    assert 0 < result["live_avs_per_decision"] <= 3
    for key in ("predictor_ms", "policy_ms", "simulation_ms"):
        assert result[key] > 0, key
    assert result["inference_ms"] == pytest.approx(result["predictor_ms"] + result["policy_ms"])
    assert result["inference_over_simulation"] == pytest.approx(result["inference_ms"] / result["simulation_ms"])


# -- uamp bench learn ------------------------------------------------------------------------------
REFS = ("keep", "max-speed", "safe-follow", "mvcm")
TINY_ROAD = {"length_m": 300.0, "num_avs": 3, "warmup_s": 20.0, "max_episode_s": 100.0, "av_window_s": 60.0}


def test_the_benchmark_is_the_bench_learn_study_at_the_default_training_settings():
    b = LearnBench()
    assert (b.layouts, b.methods, b.seeds, b.workers, b.eval_episodes) == (
        ("2lane", "3lane", "4lane"), ("rmappo", "ippo"), (0, 1, 2), 2, 20)
    st, profile, cells = learn_cells(b)
    # 3 layouts x (4 references + 2 learned methods x 3 seeds)
    assert len(cells) == len({c.key() for c in cells}) == 3 * (4 + 2 * 3) == 30
    # the same cells as `uamp grid run bench-learn --profile bench`: one source, the study file
    grid = STUDIES["bench-learn"]
    assert [c.key() for c in grid.cells(grid.profile("bench"))] == [c.key() for c in cells]
    assert profile.eval_seed == LEARN_EVAL_SEED == 2**31 + 1_000_000
    assert profile.episodes_per_iteration == TrainConfig.episodes_per_iteration  # TrainConfig's default, as asked
    for c in cells:
        assert (c.eval_seed, c.eval_episodes, c.overrides) == (LEARN_EVAL_SEED, 20, {})
        if c.learned:  # TrainConfig's and PPOConfig's defaults but for the method, layout, seed, budget and the
            # calibrated studies' learning curve (held-out checks every 20 iterations on 20 episodes)
            assert c.train == dataclasses.replace(TrainConfig(), method=c.method, scenario=c.scenario, seed=c.seed,
                                                  total_steps=b.steps, eval_every=20, eval_episodes=20)
            assert c.train.ppo == PPOConfig()
    assert {(c.scenario, c.method) for c in cells if not c.learned} == {(x, r) for x in b.layouts for r in REFS}
    # options narrow the grid, comma-separated or repeated
    b = LearnBench(layouts=("4lane,2lane",), methods=("ippo",), seeds=("3", "5"), steps=1000, eval_episodes=2)
    _, _, cells = learn_cells(b, TINY_ROAD)
    assert b.layouts == ("2lane", "4lane") and b.seeds == (3, 5)
    assert sorted((c.scenario, c.method, c.seed) for c in cells if c.learned) == [
        ("2lane", "ippo", 3), ("2lane", "ippo", 5), ("4lane", "ippo", 3), ("4lane", "ippo", 5)]
    assert all(c.overrides == TINY_ROAD and c.eval_episodes == 2 for c in cells)


@pytest.mark.parametrize("changes, message", [
    ({"layouts": ("5lane",)}, "invalid layouts='5lane': one or more of 2lane, 3lane, 4lane"),
    ({"methods": ("mvcm",)}, "invalid methods='mvcm': one or more learned methods"),
    ({"methods": ("ppo",)}, "invalid methods='ppo': one or more learned methods"),
    ({"seeds": ()}, "invalid seeds=(): one or more distinct integers"),
    ({"seeds": (0, 0)}, "invalid seeds="),
    ({"seeds": ("a",)}, "invalid seeds='a'"),
    ({"steps": 0}, "invalid steps=0: an integer >= 1"),
    ({"eval_episodes": 0}, "invalid eval_episodes=0"),
    ({"workers": 0}, "invalid workers=0: 1 to 64"),
    ({"cells_at_once": 65}, "invalid cells_at_once=65: 1 to 64"),
])
def test_bad_settings_are_refused_naming_the_field(changes, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        LearnBench(**changes)


@pytest.mark.parametrize("args, message", [
    (["--layouts", "2lane,5lane"], "error: invalid --layouts='5lane': one or more of 2lane, 3lane, 4lane"),
    (["-m", "keep"], "error: invalid --methods='keep': one or more learned methods: "),
    (["--seeds", "0,x"], "error: invalid --seeds='x': one or more distinct integers from 0 to 2147483647"),
    (["--steps", "0"], "error: invalid --steps=0: an integer >= 1"),
    (["--num-avs", "0"], "error: invalid --num-avs=0: an integer >= 1"),
])
def test_bad_options_are_one_line_errors_and_nothing_runs(tmp_path, args, message):
    result = CliRunner().invoke(app, ["bench", "learn", *args, "--store", str(tmp_path / "s")])
    assert result.exit_code == 2, result.output
    assert " ".join(result.output.split()).startswith(message), result.output
    assert "Traceback" not in result.output and not (tmp_path / "s").exists()


# -- a store written by hand: the summary's arithmetic, checked against the store's own rows ----------
def _write_result(store: Path, cell, arrived, trips, *, eval_seed: int | None = None) -> None:
    eps = [{"episode": k, "eval_seed": cell.eval_seed if eval_seed is None else eval_seed,
            **{col: 0 for col in EPISODE_COLUMNS}, "R_success": a / n, "av_trips": n, "collisions": n - a,
            "V_avg": 15.0, "T_travel": 30.0, "J_acc": 1.0} for k, (a, n) in enumerate(zip(arrived, trips))]
    learned = cell.learned
    result = {"format": "uamp-grid-cell", "version": 1, "key": cell.key(), "cell": cell.record(),
              "label": cell.label(), "versions": {},
              "train": {"agent_steps": cell.steps + 7, "iterations": 3, "wall_s": 60.0 + cell.seed} if learned else {},
              "train_wall_s": 1.0, "eval_wall_s": 0.5,
              "metrics": {"R_success": sum(arrived) / sum(trips), "V_avg": 15.0 + cell.seed, "T_travel": 30.0,
                          "J_acc": 1.0, "collisions": sum(trips) - sum(arrived), "teleports": 0, "timeouts": 0,
                          "av_trips": sum(trips)},
              "episodes": eps, "collision_causes": {"rear-end": sum(trips) - sum(arrived)},
              "behaviour": {"decisions": 100, "action_histogram": {},
                            "reference_match": {"keep": 0.95 if learned else 0.5, "max-speed": 0.1, "safe-follow": 0.1},
                            "degenerate": "keep" if learned else None}}
    folder = cell_dir(store, cell)
    folder.mkdir(parents=True)
    (folder / "result.json").write_text(json.dumps(result))


EPISODES = 12
SUCCESS = {  # per layout, the arrival probability of each method's AVs (learned: per seed)
    "2lane": {"keep": 0.5, "max-speed": 0.7, "safe-follow": 1.0, "mvcm": 1.0, "ippo": (0.8, 0.6, 0.9)},
    "3lane": {"keep": 0.8, "max-speed": 0.6, "safe-follow": 1.0, "mvcm": 0.95, "ippo": (0.7, 0.75, 0.85)},
}


def _hand_store(store: Path):
    b = LearnBench(layouts=tuple(SUCCESS), methods=("ippo",), seeds=(0, 1, 2), eval_episodes=EPISODES)
    st, profile, cells = learn_cells(b)
    rng = np.random.default_rng(2024)
    for c in cells:
        p = SUCCESS[c.scenario][c.method]
        p = p[c.seed] if isinstance(p, tuple) else p
        trips = rng.integers(8, 11, size=EPISODES)  # AVs that departed differ by episode
        # the episode's own difficulty, shared by every method (what pairing removes)
        hard = np.random.default_rng(7).uniform(-0.2, 0.2, size=EPISODES)
        arrived = [int(min(n, rng.binomial(n, float(np.clip(p + h, 0.0, 1.0))))) for n, h in zip(trips, hard)]
        _write_result(store, c, arrived, [int(n) for n in trips])
    write_tables(store)
    return st, profile, cells


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_paired_differences_are_the_mean_per_episode_difference_in_the_stores_rows(tmp_path):
    st, profile, _ = _hand_store(tmp_path)
    summary = summarize_learn(st, profile, tmp_path)
    # from episodes.csv alone: layout -> method -> episode -> success shares (one per seed)
    shares: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    keys: dict = defaultdict(lambda: defaultdict(set))
    for row in _rows(tmp_path / "episodes.csv"):
        shares[row["scenario"]][row["method"]][int(row["episode"])].append(float(row["R_success"]))
        keys[row["scenario"]][(row["method"], row["seed"])].add((row["eval_seed"], row["episode"]))
    for layout in SUCCESS:
        # every method and seed of a layout was evaluated on the very same episodes
        assert len({frozenset(k) for k in keys[layout].values()}) == 1
        assert {s for s, _ in next(iter(keys[layout].values()))} == {str(LEARN_EVAL_SEED)}
        cells = {r["method"]: float(r["R_success"]) for r in _rows(tmp_path / "cells.csv")
                 if r["scenario"] == layout and r["method"] in ("keep", "max-speed")}
        best = "keep" if cells["keep"] >= cells["max-speed"] else "max-speed"
        assert summary["layout_info"][layout]["best_fixed"] == best
        learned = [np.mean(shares[layout]["ippo"][e]) for e in range(EPISODES)]
        for key, ref in (("vs_best_fixed", best), ("vs_mvcm", "mvcm")):
            d = [learned[e] - shares[layout][ref][e][0] for e in range(EPISODES)]
            got = summary["layouts"][layout]["ippo"][key]
            assert got["reference"] == ref and got["episodes"] == EPISODES
            assert got["mean"] == pytest.approx(float(np.mean(d)), abs=1e-12)
            # the interval is the bootstrap (tests/test_metrics.py) of exactly these differences
            assert (got["low"], got["high"]) == pytest.approx(bootstrap_ci95(d, seed=0)[1:], abs=1e-12)
            assert got["low"] <= got["mean"] <= got["high"]
        # learned R_success: the t-interval over the 3 seeds' pooled values (t_{0.975,2} = 4.303)
        per_seed = [float(r["R_success"]) for r in _rows(tmp_path / "cells.csv")
                    if r["scenario"] == layout and r["method"] == "ippo"]
        half = 4.303 * float(np.std(per_seed, ddof=1)) / math.sqrt(3)
        e = summary["layouts"][layout]["ippo"]
        assert e["R_success"]["mean"] == pytest.approx(np.mean(per_seed))
        assert e["R_success"]["high"] - e["R_success"]["mean"] == pytest.approx(half, abs=1e-3)
        assert e["seeds"] == [0, 1, 2] and e["agent_steps"] == profile.steps + 7 and e["train_wall_s"] == 61.0
        assert e["degenerate"] == "keep" and e["degenerate_per_seed"] == ["keep"] * 3
        # a reference: one run, its pooled share with a bootstrap interval over its episodes
        for ref in REFS:
            r = summary["layouts"][layout][ref]
            pooled = [float(x["R_success"]) for x in _rows(tmp_path / "cells.csv")
                      if x["scenario"] == layout and x["method"] == ref]
            assert r["R_success"]["mean"] == pytest.approx(pooled[0]) and r["degenerate"] is None
            assert r["train_wall_s"] is None and r["seeds"] == []
            if r["R_success"]["mean"] < 1.0:
                assert r["R_success"]["low"] < r["R_success"]["mean"] < r["R_success"]["high"]
        assert summary["layouts"][layout][best]["vs_best_fixed"] is None  # no difference from itself
        assert summary["layouts"][layout]["mvcm"]["vs_mvcm"] is None
    # the two layouts were built so that each fixed reference is the better one once
    assert {summary["layout_info"][x]["best_fixed"] for x in SUCCESS} == {"keep", "max-speed"}
    assert summary["missing"] == []


def test_pairing_removes_the_episodes_spread(tmp_path):
    """A method exactly 0.1 better than max-speed on every episode: the paired interval has no width,
    though the episodes' success varies from 0.2 to 0.9."""
    b = LearnBench(layouts=("2lane",), methods=("ippo",), seeds=(0, 1), eval_episodes=8)
    st, profile, cells = learn_cells(b)
    base = [2, 9, 5, 3, 8, 4, 6, 7]  # arrived of 10, per episode
    for c in cells:
        arrived = {"keep": [max(a - 1, 0) for a in base], "max-speed": base,
                   "ippo": [a + 1 for a in base]}.get(c.method, [10] * 8)
        _write_result(tmp_path, c, arrived, [10] * 8)
    got = summarize_learn(st, profile, tmp_path)["layouts"]["2lane"]["ippo"]["vs_best_fixed"]
    assert got["reference"] == "max-speed"
    assert (got["mean"], got["low"], got["high"]) == pytest.approx((0.1, 0.1, 0.1))


def test_cells_evaluated_on_other_episodes_cannot_be_paired(tmp_path):
    b = LearnBench(layouts=("2lane",), methods=("ippo",), seeds=(0,), eval_episodes=3)
    st, profile, cells = learn_cells(b)
    for c in cells:
        _write_result(tmp_path, c, [1, 2, 3], [3, 3, 3], eval_seed=LEARN_EVAL_SEED + (c.method == "mvcm"))
    with pytest.raises(ValueError, match="different episodes"):
        summarize_learn(st, profile, tmp_path)


def test_missing_cells_are_listed_and_the_rest_summarised(tmp_path):
    b = LearnBench(layouts=("2lane",), methods=("ippo",), seeds=(0, 1), eval_episodes=3)
    st, profile, cells = learn_cells(b)
    for c in cells:
        if not (c.method == "ippo" and c.seed == 1):
            _write_result(tmp_path, c, [1, 2, 3], [3, 3, 3])
    summary = summarize_learn(st, profile, tmp_path)
    assert summary["missing"] == ["2lane/ippo/s1"] and summary["layouts"]["2lane"]["ippo"]["seeds"] == [0]


# -- a real (tiny) benchmark through the command line --------------------------------------------------
TINY_ARGS = ["--layouts", "2lane", "-m", "ippo", "--seeds", "0,1", "--steps", "1500", "--eval-episodes", "2",
             "--workers", "1", *(x for k, v in TINY_ROAD.items() for x in (f"--{k.replace('_', '-')}", str(v)))]


@pytest.fixture(scope="module")
def tiny_bench(tmp_path_factory):
    """One layout, IPPO with 2 seeds of 1,500 steps on a 300 m road with 3 AVs (about 20 s)."""
    tmp = tmp_path_factory.mktemp("bench-learn")
    result = CliRunner().invoke(app, ["bench", "learn", *TINY_ARGS, "--store", str(tmp / "store"),
                                      "--json", str(tmp / "bench.json")], env={"COLUMNS": "250"})
    assert result.exit_code == 0, result.output
    return tmp, result.output


def test_a_tiny_benchmark_prints_its_table_and_writes_the_json_contract(tiny_bench):
    tmp, output = tiny_bench
    data = json.loads((tmp / "bench.json").read_text())
    assert list(data["layouts"]) == ["2lane"]
    layout = data["layouts"]["2lane"]
    assert list(layout) == [*REFS, "ippo"]
    for method, e in layout.items():
        for k in ("R_success", "V_avg", "T_travel", "J_acc"):
            assert set(e[k]) == {"mean", "low", "high"}, (method, k)
        assert 0.0 <= e["R_success"]["mean"] <= 1.0 and "degenerate" in e and e["av_trips"] >= 1
    e = layout["ippo"]
    assert e["seeds"] == [0, 1] and e["agent_steps"] >= 1500 and e["train_wall_s"] > 0
    best = data["layout_info"]["2lane"]["best_fixed"]
    assert best == ("keep" if layout["keep"]["R_success"]["mean"] >= layout["max-speed"]["R_success"]["mean"]
                    else "max-speed")
    for key, ref in (("vs_best_fixed", best), ("vs_mvcm", "mvcm")):
        assert e[key]["reference"] == ref and e[key]["low"] <= e[key]["mean"] <= e[key]["high"]
    assert data["settings"]["seeds"] == [0, 1] and data["settings"]["steps"] == 1500
    assert data["settings"]["eval_seed"] == LEARN_EVAL_SEED and data["settings"]["overrides"] == TINY_ROAD
    # the paired difference, recomputed from the store's per-episode rows
    rows = _rows(tmp / "store" / "episodes.csv")
    assert len({(r["eval_seed"], r["episode"]) for r in rows}) == 2
    assert all(sorted((x["eval_seed"], x["episode"]) for x in rows if x["key"] == r["key"])
               == [(str(LEARN_EVAL_SEED), "0"), (str(LEARN_EVAL_SEED), "1")] for r in rows)
    share = defaultdict(lambda: defaultdict(list))
    for r in rows:
        share[r["method"]][r["episode"]].append(float(r["R_success"]))
    d = [np.mean(share["ippo"][ep]) - share["mvcm"][ep][0] for ep in ("0", "1")]
    assert e["vs_mvcm"]["mean"] == pytest.approx(float(np.mean(d)))
    out = " ".join(output.split())
    assert "2lane: 2 held-out episodes of traffic seed 2148483648" in out and f"Δ vs {best}" in out
    assert "ippo (2 seeds)" in out and "mvcm (1 run)" in out


def test_a_second_run_on_the_same_store_trains_and_evaluates_nothing(tiny_bench, monkeypatch):
    import uamp.experiments.grid as grid

    tmp, _ = tiny_bench
    store = tmp / "store"
    before = {p.name: (p / "result.json").stat().st_mtime_ns for p in (store / "cells").iterdir()}
    assert len(before) == 6

    def refuse(*_args, **_kwargs):
        raise AssertionError("a finished cell was run again")

    monkeypatch.setattr(grid, "Trainer", refuse)
    monkeypatch.setattr(grid, "run_episodes", refuse)
    result = CliRunner().invoke(app, ["bench", "learn", *TINY_ARGS, "--store", str(store),
                                      "--json", str(tmp / "again.json")])
    assert result.exit_code == 0, result.output
    assert "6 cells" in result.output and "6 already done" in result.output
    assert {p.name: (p / "result.json").stat().st_mtime_ns for p in (store / "cells").iterdir()} == before
    first, again = (json.loads((tmp / f).read_text()) for f in ("bench.json", "again.json"))
    assert again["layouts"] == first["layouts"]


def test_bench_train_splits_each_iteration_into_collection_and_the_serial_update(monkeypatch):
    """The figures come from the runs' metrics lines; the bound is Amdahl's for a serial update."""
    import uamp.experiments.bench as bench

    # Made-up metrics of the two runs (the first line of each, start-up, is not timed): with 1 worker
    # collection takes 2.0 s and the update 0.4 s; with 2 workers 1.25 s and 0.2 s (+ 0.1 s predictor).
    lines = {1: {"time/collect_s": 2.0, "time/update_s": 0.4, "time/predictor_s": 0.0},
             2: {"time/collect_s": 1.25, "time/update_s": 0.2, "time/predictor_s": 0.1}}
    ran: list[int] = []

    class FakeTrainer:
        def __init__(self, cfg, run_dir):
            self.workers = cfg.workers

        def run(self, progress, stop_after_iterations):
            ran.append(self.workers)

    def read_metrics(_run_dir):
        w = ran[-1]
        row = {**lines[w], "rollout/agent_steps": 1000, "time/sim_share": 0.7, "time/inference_share": 0.1,
               "time/update_share": 0.2}
        wall = lines[w]["time/collect_s"] + lines[w]["time/update_s"] + lines[w]["time/predictor_s"]
        return [{}, {**row, "time/steps_per_s": 1000 / wall}, {**row, "time/steps_per_s": 1000 / wall}]

    side: list[list[int]] = []

    def side_by_side_runs(configs, iterations):  # two runs of 1 worker: 1800 + 1200 steps in 10 - 4 s
        side.append([c.workers for c in configs])
        return [(1800, 4.0, 10.0, 1.0), (1200, 5.0, 9.0, 1.0)]

    bare: list[tuple] = []

    def bench_env(config, *, episodes, seed, repeats, progress):  # bare libsumo: 250 decisions/s x 2 live AVs
        bare.append((config.scenario.num_avs, episodes, seed, repeats))
        return {"episodes": episodes, "decisions": 100, "mean_active_avs": 2.0, "bare_decisions_per_s": 250.0,
                "bare_seconds": [0.4] * repeats}

    monkeypatch.setattr(bench, "Trainer", FakeTrainer)
    monkeypatch.setattr(bench, "read_metrics", read_metrics)
    monkeypatch.setattr(bench, "side_by_side_runs", side_by_side_runs)
    monkeypatch.setattr(bench, "bench_env", bench_env)
    out = bench.bench_train(iterations=2, overrides={"num_avs": 4}, bare_episodes=2, bare_repeats=1, seed=7)
    assert ran == [1, 2] and side == [[1, 1]]
    assert bare == [(4, 2, 7, 1)]  # the training runs' scenario, its traffic from the bench's seed
    assert out["bare_agent_decisions_per_s"] == pytest.approx(500.0)
    assert out["efficiency_1"] == pytest.approx(1000 / 2.4 / 500) and out["efficiency_2"] == pytest.approx(1000 / 1.55 / 500)
    assert out["agent_steps_per_s_side_by_side"] == pytest.approx(3000 / 6.0)
    assert out["side_by_side_scaling"] == pytest.approx(500 / (1000 / 2.4))
    assert out["collect_s_1"] == pytest.approx(2.0) and out["collect_s_2"] == pytest.approx(1.25)
    # the collection alone: 2 x 1000 steps in 2 x 2.0 s (1 worker), in 2 x 1.25 s (2), over 500
    assert out["collect_efficiency_1"] == pytest.approx(1000 / 2.0 / 500)
    assert out["collect_efficiency_2"] == pytest.approx(1000 / 1.25 / 500)
    # 1000 steps per iteration of the default 8 episodes; the yardstick's 100 decisions over 2 episodes x 2 AVs
    assert out["agent_steps_per_episode_1"] == pytest.approx(1000 / 8) and out["bare_agent_decisions_per_episode"] == 100
    assert out["update_s_1"] == pytest.approx(0.4) and out["update_s_2"] == pytest.approx(0.3)
    assert out["scaling"] == pytest.approx(2.4 / 1.55)  # 1000 steps in 2.4 s against 1000 in 1.55 s
    assert out["collect_scaling"] == pytest.approx(1.6)
    assert out["scaling_bound"] == pytest.approx(2.4 / (1.0 + 0.3))  # collection halved, update as it is


def test_side_by_side_runs_are_rated_over_the_span_they_share_the_machine():
    """All timed steps over first start to last end: a run that ends early does not make the pair faster."""
    from uamp.experiments.bench import side_by_side_rate

    assert side_by_side_rate([(600, 0.0, 3.0, -1.0), (600, 1.0, 4.0, -1.0)]) == pytest.approx(1200 / 4.0)
    # One run alone: its own steps over its own span.
    assert side_by_side_rate([(300, 10.0, 12.0, 9.0)]) == pytest.approx(150.0)
    with pytest.raises(ValueError, match="no side-by-side run"):
        side_by_side_rate([])


def test_side_by_side_runs_train_in_two_processes_at_once(tmp_path):
    """Two real 1-worker runs (a 300 m road, 1 episode per iteration): each reports its timed steps and
    a span after its start-up iteration, and each process began before the other's run ended (they ran
    at once, not in turn; the timed spans themselves are too short to overlap reliably)."""
    from uamp.experiments.bench import side_by_side_runs

    cfg = TrainConfig(method="ippo", scenario="2lane", overrides=dict(TINY_ROAD), total_steps=10**9, workers=1,
                      seed=0, episodes_per_iteration=1, eval_every=0)
    runs = side_by_side_runs([cfg, cfg], 3)  # 3 timed iterations each: far longer than their start-up skew
    assert len(runs) == 2
    for steps, start, end, began in runs:
        assert steps > 0 and began < start < end
    (_, _, a_end, a_began), (_, _, b_end, b_began) = runs
    assert max(a_began, b_began) < min(a_end, b_end)


def test_a_side_by_side_run_that_fails_is_reported_and_none_is_left_running():
    from uamp.experiments.bench import side_by_side_runs

    cfg = TrainConfig(method="ippo", scenario="2lane", overrides=dict(TINY_ROAD), total_steps=10**9, workers=1,
                      seed=0, episodes_per_iteration=1, eval_every=0)
    bad = dataclasses.replace(cfg, method="mvcm")  # not learned: the Trainer refuses it in the child
    before = {c.pid for c in psutil.Process().children(recursive=True)}
    with pytest.raises(RuntimeError, match="side-by-side training run failed: .*mvcm"):
        side_by_side_runs([bad, bad], 1)
    assert {c.pid for c in psutil.Process().children(recursive=True)} <= before


@pytest.mark.parametrize("method", ["rmappo", "uamp"])
def test_bench_train_prints_and_writes_the_training_efficiency_against_bare_libsumo(method, small, tmp_path):
    """A tiny real benchmark: the efficiency of each worker count is its agent steps per second over
    bare libsumo's agent decisions per second on the same scenario (decisions/s x live AVs per
    decision, both in the JSON), in the table and in the JSON beside the other figures."""
    out = tmp_path / "train.json"
    args = ["bench", "train", "-m", method, "--iterations", "1", "--episodes-per-iteration", "1",
            "--bare-episodes", "1", "--bare-repeats", "1", "--json", str(out),
            *(f"--{k.replace('_', '-')}={v}" for k, v in small.items())]
    result = CliRunner().invoke(app, args, env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    bare = data["bare"]
    assert bare["episodes"] == 1 and len(bare["bare_seconds"]) == 1 and 0 < bare["mean_active_avs"] <= 3
    bare_agent = bare["bare_decisions_per_s"] * bare["mean_active_avs"]
    assert data["bare_agent_decisions_per_s"] == pytest.approx(bare_agent)
    for k in (1, 2):
        assert data[f"efficiency_{k}"] == pytest.approx(data[f"agent_steps_per_s_{k}"] / bare_agent)
    for key in ("agent_steps_per_s_1", "agent_steps_per_s_2", "shares_1", "collect_s_2", "update_s_1", "scaling",
                "scaling_bound", "agent_steps_per_s_side_by_side", "side_by_side_scaling"):
        assert key in data, key  # the figures it had before
    row = next((line for line in result.output.splitlines() if "efficiency" in line), "")
    assert f"{data['efficiency_1']:.3f}" in row and f"{data['efficiency_2']:.3f}" in row
    assert f"{data['bare_agent_decisions_per_s']:.0f} agent decisions/s" in result.output
