"""What studies cost (``uamp grid plan``): measured compute of finished cells, estimates of the rest
from per-method rates, and a cell shared by two studies counted once. Every expected figure is
worked out by hand from the wall times written into the hand-made results."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from uamp.atomic import write_json
from uamp.cli import app
from uamp.experiments.compute import Rates, cell_compute_s, plan, rates_from
from uamp.experiments.grid import Cell, cell_dir


def _result(cell: Cell, *, wall_s: float, train_wall_s: float, eval_wall_s: float, agent_steps: int) -> dict:
    """A finished cell as ``result.json`` holds it, with the wall times given."""
    return {"format": "uamp-grid-cell", "key": cell.key(), "cell": cell.record(), "label": cell.label(),
            "versions": {"uamp": "test"}, "episodes": [],
            "train": {"agent_steps": agent_steps, "wall_s": wall_s} if cell.learned else {},
            "train_wall_s": train_wall_s, "eval_wall_s": eval_wall_s,
            "metrics": {"R_success": 1.0, "V_avg": 15.0, "T_travel": 30.0, "J_acc": 0.5, "collisions": 0,
                        "teleports": 0, "timeouts": 0, "av_trips": 20}}


def _finish(store, cell: Cell, **times) -> dict:
    result = _result(cell, **times)
    write_json(cell_dir(store, cell) / "result.json", result)
    return result


def test_a_cells_compute_is_its_longer_training_record_plus_its_evaluation():
    cell = Cell.of("3lane", "rmappo", 0, steps=1000)
    # resumed: every session's iterations (wall_s 300) exceed this session's training with checks (120)
    assert cell_compute_s(_result(cell, wall_s=300.0, train_wall_s=120.0, eval_wall_s=7.0, agent_steps=1000)) == 307.0
    # one session: its checks make train_wall_s the longer
    assert cell_compute_s(_result(cell, wall_s=100.0, train_wall_s=130.0, eval_wall_s=7.0, agent_steps=1000)) == 137.0
    rule = Cell.of("3lane", "mvcm", 0)
    assert cell_compute_s(_result(rule, wall_s=0.0, train_wall_s=0.0, eval_wall_s=9.5, agent_steps=0)) == 9.5


def test_rates_are_medians_per_agent_step_by_method_and_number_of_avs():
    # rMAPPO with 10 AVs (the 3lane preset): 2, 4 and 9 ms per agent step -> median 4 ms; evaluation
    # 10, 20, 30 s of 10 episodes -> median 2 s per episode
    tens = [(Cell.of("3lane", "rmappo", s, steps=1000, eval_episodes=10), ms, ev)
            for s, ms, ev in ((0, 2, 10), (1, 4, 20), (2, 9, 30))]
    five = Cell.of("3lane", "rmappo", 0, {"num_avs": 5}, steps=1000, eval_episodes=10)
    results = [_result(c, wall_s=ms * 1.0, train_wall_s=0.0, eval_wall_s=ev, agent_steps=1000) for c, ms, ev in tens]
    results.append(_result(five, wall_s=20.0, train_wall_s=0.0, eval_wall_s=40.0, agent_steps=1000))  # 20 ms/step
    results.append(_result(Cell.of("3lane", "mvcm", 0, eval_episodes=10), wall_s=0.0, train_wall_s=0.0,
                           eval_wall_s=12.0, agent_steps=0))
    # a result that does not record every session's iterations gives no rate (it could be a resumed run's last)
    old = _result(Cell.of("3lane", "rmappo", 3, steps=1000, eval_episodes=10), wall_s=0.0, train_wall_s=0.001,
                  eval_wall_s=0.0, agent_steps=1000)
    del old["train"]["wall_s"]
    results.append(old)
    rates = Rates.measured(results)
    ten = rates.by_avs[("rmappo", 10)]
    assert ten.train_s_per_step == pytest.approx(0.004) and ten.eval_s_per_episode == 2.0 and ten.cells == 3
    assert rates.by_avs[("rmappo", 5)].train_s_per_step == pytest.approx(0.020)
    # the method alone: 2, 4, 9, 20 ms -> median 6.5 ms; evaluation 1, 2, 3, 4 s per episode -> 2.5
    assert rates.by_method["rmappo"].train_s_per_step == pytest.approx(0.0065)
    assert rates.by_method["rmappo"].eval_s_per_episode == 2.5 and rates.by_method["rmappo"].cells == 4
    assert rates.by_method["mvcm"].train_s_per_step == 0.0 and rates.by_method["mvcm"].eval_s_per_episode == 1.2
    # a 300k cell of 10 AVs at 4 ms per step, plus 20 episodes at 2 s; 20 AVs falls back to the method
    est, exact = rates.estimate_s(Cell.of("3lane", "rmappo", 7, steps=300_000, eval_episodes=20))
    assert est == pytest.approx(1240.0) and exact
    est, exact = rates.estimate_s(Cell.of("3lane", "rmappo", 7, {"num_avs": 20}, steps=300_000, eval_episodes=20))
    assert est == pytest.approx(300_000 * 0.0065 + 20 * 2.5) and not exact
    assert rates.estimate_s(Cell.of("3lane", "ippo", 0, steps=1000)) is None


def test_a_plan_counts_a_shared_cell_once_and_measures_what_is_done(tmp_path):
    store = tmp_path / "store"
    shared = Cell.of("3lane", "rmappo", 0, steps=1000)
    shared_rule = Cell.of("3lane", "mvcm", 0)
    own = Cell.of("3lane", "rmappo", 1, {"num_avs": 5}, steps=2000)
    unrated = Cell.of("3lane", "ippo", 0, steps=1000)
    _finish(store, shared, wall_s=50.0, train_wall_s=40.0, eval_wall_s=10.0, agent_steps=1000)  # 60 s, 50 ms/step
    first = ("first", [shared, shared_rule])
    second = ("second", [shared, shared_rule, own, unrated, own])  # a cell listed twice is one cell
    rates = Rates.measured([_result(shared, wall_s=50.0, train_wall_s=40.0, eval_wall_s=10.0, agent_steps=1000),
                            _result(shared_rule, wall_s=0.0, train_wall_s=0.0, eval_wall_s=8.0, agent_steps=0)])
    a, b = plan([first, second], store, rates)
    assert (a.cells, a.learned, a.new, a.new_learned, a.done) == (2, 1, 2, 1, 1)
    assert a.done_s == 60.0
    assert a.todo_s == 8.0 and a.rough == 0 and a.unrated == ()  # MVCM: its evaluation only
    assert (b.cells, b.learned, b.new, b.new_learned, b.done, b.done_s) == (4, 3, 2, 2, 0, 0.0)
    # 5 AVs has no rate of its own: rMAPPO's 50 ms per step for 2000 steps, plus 10 s; IPPO has no rate at all
    assert b.todo_s == pytest.approx(110.0) and b.rough == 1 and b.unrated == ("ippo",)
    # the other order moves the shared cells to the study that comes first
    b2, a2 = plan([second, first], store, rates)
    assert (b2.new, a2.new, a2.done_s, a2.todo_s) == (4, 0, 0.0, 0.0)
    assert b2.done_s == 60.0 and b2.todo_s == pytest.approx(8.0 + 110.0)


def test_rates_from_reads_only_finished_cells(tmp_path):
    store = tmp_path / "s"
    done = Cell.of("2lane", "ippo", 0, steps=1000)
    _finish(store, done, wall_s=3.0, train_wall_s=1.0, eval_wall_s=2.0, agent_steps=1000)
    broken = cell_dir(store, Cell.of("2lane", "ippo", 1, steps=1000))
    broken.mkdir(parents=True)
    (broken / "result.json").write_text("{ truncated")
    rates = rates_from([store])
    assert rates.by_method["ippo"].cells == 1 and rates.by_method["ippo"].train_s_per_step == pytest.approx(0.003)


def test_grid_plan_prints_and_writes_the_figures(tmp_path):
    store = tmp_path / "store"
    study = tmp_path / "tiny.yaml"
    study.write_text("name: tiny\ntitle: Tiny\nconditions:\n  - {label: 2-Lane, preset: 2lane}\n"
                     "methods: [mvcm, ippo]\n")
    from uamp.experiments.studies import study as load_study
    st = load_study(str(study))
    cells = st.cells(st.profile("smoke"))
    learned = [c for c in cells if c.learned]
    rule = [c for c in cells if not c.learned]
    assert learned and len(rule) == 1
    _finish(store, learned[0], wall_s=float(learned[0].steps) * 0.01, train_wall_s=0.0, eval_wall_s=4.0,
            agent_steps=learned[0].steps)
    out = tmp_path / "plan.json"
    result = CliRunner().invoke(app, ["grid", "plan", str(study), "--profile", "smoke", "--store", str(store),
                                      "--json", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(out.read_text())
    (row,) = data["studies"]
    assert row["cells"] == len(cells) and row["done"] == 1
    assert row["done_s"] == pytest.approx(learned[0].steps * 0.01 + 4.0)
    # the other seeds at 10 ms per agent step plus 4 s; MVCM has no finished cell to give it a rate
    others = learned[1:]
    assert row["todo_s"] == pytest.approx(sum(c.steps * 0.01 + 4.0 for c in others))
    assert row["unrated"] == ["mvcm"]
    assert "no rate for mvcm" in " ".join(result.output.split())
    assert data["total"]["cells"] == len(cells) and data["total"]["done"] == 1
    assert data["total"]["todo_wall_h"] == pytest.approx(data["total"]["todo_h"]) and "cells at once" not in result.output
    # two lanes: the same cell time, half of it as wall time
    result = CliRunner().invoke(app, ["grid", "plan", str(study), "--profile", "smoke", "--store", str(store),
                                      "--cells-at-once", "2", "--json", str(out)])
    assert result.exit_code == 0, result.output
    two = json.loads(out.read_text())["total"]
    assert two["todo_h"] == pytest.approx(data["total"]["todo_h"]) and two["cells_at_once"] == 2
    assert two["todo_wall_h"] == pytest.approx(sum(c.steps * 0.01 + 4.0 for c in others) / 3600 / 2)
    assert f"with 2 cells at once about {two['todo_wall_h']:.2f} h of wall time" in " ".join(result.output.split())


@pytest.mark.parametrize("args, message", [
    (["--rates-from", "{missing}"], "error: invalid --rates-from="),
    ([], "error: invalid --store="),  # no rates given and the store has no cells to take them from
    (["--profile", "nonesuch"], "profile"),
    (["--cells-at-once", "0"], "error: invalid --cells-at-once=0: an integer >= 1"),
])
def test_grid_plan_bad_input_is_one_clear_line(tmp_path, args, message):
    args = [a.format(missing=tmp_path / "nowhere") for a in args]
    out = tmp_path / "plan.json"
    result = CliRunner().invoke(app, ["grid", "plan", "demo", "--store", str(tmp_path), *args, "--json", str(out)])
    assert result.exit_code == 2
    text = " ".join(result.output.split())
    assert message in text and "Traceback" not in result.output, result.output
    assert not out.exists()
