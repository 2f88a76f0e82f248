"""A script that trains or runs a grid at its top level, without `if __name__ == "__main__":`, is told
so at once: every spawned worker or lane imports the main script again (docs/design.md, "Workers")."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from uamp.experiments.workers import BOOTSTRAP_EXIT

HINT = 'put the script\'s work under `if __name__ == "__main__":`'

UNGUARDED = {
    "train": """
        import uamp
        uamp.train("ippo", "3lane", total_steps=40, workers=1, episodes_per_iteration=1, eval_every=0,
                   run_dir=RUN, overrides=SMALL)
    """,
    "grid": """
        from uamp.experiments.grid import Cell, run_grid
        cells = [Cell.of("3lane", "mvcm", 0, SMALL, eval_episodes=1),
                 Cell.of("3lane", "keep", 0, SMALL, eval_episodes=1)]
        run_grid(cells, RUN, workers=1, cells_at_once=2)
    """,
    # one cell after another: the first cell's rollout worker ends so, and the grid stops rather
    # than fail each learned cell in turn
    "grid-sequential": """
        from uamp.experiments.grid import Cell, run_grid
        cells = [Cell.of("3lane", "ippo", s, SMALL, steps=40, episodes_per_iteration=1, eval_episodes=1)
                 for s in (0, 1)]
        run_grid(cells, RUN, workers=1, cells_at_once=1)
    """,
}


@pytest.mark.parametrize("what", sorted(UNGUARDED))
def test_an_unguarded_script_stops_at_once_with_the_guard_to_add(what, small, tmp_path):
    script = tmp_path / "unguarded.py"
    script.write_text(f"RUN = {str(tmp_path / 'run')!r}\nSMALL = {small!r}\n" + textwrap.dedent(UNGUARDED[what]))
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300,
                          cwd=tmp_path)
    out = done.stdout + done.stderr
    assert done.returncode not in (0, BOOTSTRAP_EXIT), out  # the parent fails; only the child exits 78
    assert HINT in out, out
    assert "restarting a worker" not in out, out  # no restarts: every one would import the script again
    assert "is in use by another run" not in out, out
    assert "failed" not in out, out  # no cell is reported failed and skipped: the run stops


def test_the_same_script_with_the_guard_runs(small, tmp_path):
    script = tmp_path / "guarded.py"
    body = textwrap.indent(textwrap.dedent(UNGUARDED["grid"]), "    ")
    script.write_text(f"RUN = {str(tmp_path / 'run')!r}\nSMALL = {small!r}\nif __name__ == '__main__':\n{body}")
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert len(list((tmp_path / "run" / "cells").glob("*/result.json"))) == 2
