"""Progress that works in logs: plain lines in a pipe, as they happen; bars within 80 columns that move
within an iteration; a grid's ETA (docs/design.md, "Progress")."""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys
from dataclasses import dataclass

import pytest
from rich.cells import cell_len
from rich.console import Console

from uamp.cli.common import GridEta, TrainProgress, cell_progress, progress_bar, train_bar
from uamp.experiments.train import read_metrics

TINY_RUN = ["-m", "ippo", "--steps", "150", "--episodes-per-iteration", "1", "--eval-every", "0",
            "--eval-episodes", "1", "--hidden", "16", "--hidden", "16", "--epochs", "1", "--workers", "1",
            "--length-m", "300", "--num-avs", "3", "--warmup-s", "20", "--av-window-s", "30", "--max-episode-s", "60"]
"""a few iterations of one short episode each"""


def test_piped_train_prints_one_line_per_iteration_as_it_happens(tmp_path):
    run = tmp_path / "run"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # a pipe as users have it: buffered
    proc = subprocess.Popen([sys.executable, "-m", "uamp.cli", "train", *TINY_RUN, "--run-dir", str(run)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        lines, seen_first = [], None
        for line in proc.stdout:
            lines.append(line.rstrip("\n"))
            if seen_first is None and " iteration 1:" in line:
                # read while the run goes on: later iterations and the final evaluation are still to come
                seen_first = (proc.poll(), (run / "checkpoints" / "final.pt").exists(), len(read_metrics(run)))
        err = proc.stderr.read()
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err[-2000:]
    assert seen_first == (None, False, 1)
    rows = read_metrics(run)
    assert len(rows) >= 2 and rows[-1]["agent_steps"] >= 150
    iteration_lines = [line for line in lines if re.match(r"ippo on 3lane iteration \d+:", line)]
    assert [line.split(":")[1].split(" agent steps")[0].strip() for line in iteration_lines] == \
        [f"{r['agent_steps']}/150" for r in rows]  # one line per metrics row, with its steps
    assert "━" not in err and not [line for line in lines if "eta" in line and "━" in line]  # no bar in a pipe


def _rendered(progress, width: int = 200) -> list[str]:
    out = Console(file=io.StringIO(), width=width, force_terminal=True, color_system=None)
    out.print(progress.get_renderable())
    return [line.rstrip() for line in out.file.getvalue().splitlines() if line.strip()]


def test_the_bars_fit_80_columns_with_every_field_whole():
    train = train_bar(Console(file=io.StringIO()))
    task = train.add_task("uamp-no-intent", total=999_900, completed=999_000, done=1, left=900,
                          rate="99.9k/s", success="held-out 0.95")
    train.tasks[0].start_time -= 35_999  # elapsed 9:59:59, and an ETA of hours
    grid = progress_bar(Console(file=io.StringIO()))
    grid.add_task("  3lane[density_vph=1600.0,num_avs=20,style_mix=aggressive]/uamp-no-intent/s2",
                  total=999_900, completed=999_000)
    for progress in (train, grid):
        lines = _rendered(progress)  # as wide as it wants to be
        assert lines and max(cell_len(line) for line in lines) <= 80, lines
    (line,) = _rendered(train, width=80)
    for part in ("uamp-no-intent", "999.0k/999.9k", "99.9k/s", "held-out 0.95", "9:59:59 eta "):
        assert part in line
    assert train.tasks[task].total == 999_900


def test_the_train_bar_moves_and_has_an_eta_within_the_first_iteration():
    progress = TrainProgress("rmappo", "3lane", total=1000, start=0, live=True, out=Console(file=io.StringIO()))
    progress.bar.tasks[0].start_time -= 10.0  # 10 s into the run
    (before,) = _rendered(progress.bar)
    assert "0/1000" in before and "eta -:--:--" in before
    progress.episode(100)  # the first episode arrived: no iteration has ended
    (after,) = _rendered(progress.bar)
    # 900 steps left at 100 steps per 10 s: 90 s
    assert "100/1000" in after and "0:00:10 eta 0:01:30" in after


@dataclass(frozen=True)
class FakeCell:
    name: str
    steps: int
    learned: bool = True

    def key(self) -> str:
        return self.name

    def label(self) -> str:
        return f"3lane/{self.name}/s0"


def test_the_grid_eta_is_the_budget_left_at_this_sessions_pace():
    eta = GridEta([FakeCell("a", 1000), FakeCell("b", 3000), FakeCell("mvcm", 0, learned=False)])
    assert eta.left == 4000 and eta.eta_s(5.0) is None  # nothing trained yet: no ETA
    eta.steps("a", 500)
    assert eta.eta_s(50.0) == pytest.approx(3500 * 50 / 500)
    eta.reached("b", 1000)  # b resumed with 1000 steps of an earlier session: less left, no faster pace
    assert eta.left == 2500 and eta.eta_s(50.0) == pytest.approx(2500 * 50 / 500)
    eta.finished("mvcm", ran=True)  # a rule-based cell is time, not work
    eta.finished("a", ran=True)
    assert eta.left == 2000 and eta.eta_s(100.0) == pytest.approx(2000 * 100 / 1000)
    eta.finished("b", ran=False)  # failed: nothing left of it, and no work credited
    assert eta.left == 0 and eta.session == 1000 and eta.eta_s(100.0) == 0.0
    rule_based = GridEta([FakeCell(m, 0, learned=False) for m in ("keep", "idm", "mvcm", "max-speed")])
    rule_based.finished("keep", ran=True)
    assert rule_based.eta_s(10.0) == pytest.approx(3 * 10.0)  # one cell a unit


def test_a_piped_grid_prints_a_line_per_iteration_and_per_finished_cell():
    out = Console(file=io.StringIO(), width=80)
    cells = [FakeCell("rmappo", 200), FakeCell("mvcm", 0, learned=False)]
    with cell_progress(cells, done_before=1, live=False, out=out) as hooks:
        hooks["on_cell"](FakeCell("ippo", 200), "skipped")  # done before: no line
        hooks["on_start"](cells[0])
        for it, steps in enumerate((90, 180, 270), start=1):
            hooks["on_episode"](cells[0], 90)
            hooks["on_iteration"](cells[0], {"iteration": it, "agent_steps": steps, "time/steps_per_s": 45.0,
                                             "rollout/success": 0.5})
        hooks["on_cell"](cells[0], "done")
        hooks["on_start"](cells[1])
        hooks["on_cell"](cells[1], "failed: ValueError: x")
    lines = out.file.getvalue().splitlines()
    assert lines[:3] == [f"  3lane/rmappo/s0 iteration {i}: {s}/200 agent steps, 45 steps/s, success 0.50"
                         for i, s in ((1, 90), (2, 180), (3, 270))]
    assert [line.split(" (")[0] for line in lines[3:]] == ["[2/3] 3lane/rmappo/s0: done",
                                                           "[3/3] 3lane/mvcm/s0: failed: ValueError: x"]
    assert all(cell_len(line) <= 80 for line in lines)


def test_cells_running_at_once_each_have_their_own_bar_and_an_ended_ones_is_reused():
    out = Console(file=io.StringIO(), width=120, force_terminal=True)
    a, b, c = FakeCell("rmappo", 200), FakeCell("ippo", 400), FakeCell("uamp", 300)
    with cell_progress([a, b, c], done_before=0, live=True, out=out) as hooks:
        hooks["on_start"](a)
        hooks["on_start"](b)
        hooks["on_episode"](a, 50)
        hooks["on_episode"](b, 120)
        hooks["on_cell"](a, "done")
        hooks["on_start"](c)
        hooks["on_episode"](c, 30)
    last = re.sub(r"\x1b\[[0-9;?]*[A-Za-z]", "", out.file.getvalue()).split("\r")[-1]
    bars = {line.split()[0]: line.split()[2] for line in last.splitlines() if line.startswith("  3lane/")}
    # a ended (its line printed, its bar hidden and reused by c); b and c each count their own steps
    assert bars == {"3lane/ippo/s0": "120/400", "3lane/uamp/s0": "30/300"}
