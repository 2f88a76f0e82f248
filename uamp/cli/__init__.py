"""The ``uamp`` command line.

Every command that prints a table accepts ``--json PATH`` and writes the same
figures there (atomically); bad input ends with a one-line error naming what
was wrong and what is allowed (exit code 2), never a traceback. Options are
derived from the config dataclasses (:mod:`uamp.cli.options`): a default or a
help text lives in one place, the dataclass field.

``scenario``, ``eval``, ``train`` (:mod:`uamp.cli.run`); ``bench ...``
(:mod:`uamp.cli.bench`); ``intent ...`` (:mod:`uamp.cli.intent`); ``grid ...``,
``report``, ``claims``, ``render`` (:mod:`uamp.cli.grid`); ``tune`` (:mod:`uamp.cli.tune`).
"""

from __future__ import annotations

import sys

import typer

from uamp.cli import bench, calibrate, grid, intent, run, tune

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Uncertainty-aware motion planning for AVs in mixed traffic, on SUMO.")
run.register(app)
app.add_typer(bench.bench_app, name="bench")
app.add_typer(intent.intent_app, name="intent", help="The intent predictor: record data, train, evaluate calibration.")
grid.register(app)
calibrate.register(app)
tune.register(app)

__all__ = ["app"]

if __name__ == "__main__":  # pragma: no cover
    sys.exit(app())
