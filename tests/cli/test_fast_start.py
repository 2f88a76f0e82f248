"""A fast start: `uamp --help`, `uamp CMD --help` and a refused option import none of the heavy
libraries (torch, scipy, SUMO, matplotlib, Optuna, Ray, rliable, numba, pandas); the commands import
them when they run. Checked in fresh processes, as a user starts them; the property, not a time.
(numpy comes with Gymnasium, whose ids `import uamp` registers: about a quarter of a second.)"""

from __future__ import annotations

import json
import subprocess
import sys

from typer.testing import CliRunner

from uamp.cli import app

HEAVY = ("torch", "scipy", "matplotlib", "optuna", "ray", "libsumo", "traci", "sumolib", "rliable", "numba", "pandas",
         "tensorboard")
"""top-level packages none of which the command line may import to start"""

PROBE = r"""
import json, sys
from typer.main import get_command
from typer.testing import CliRunner
from uamp.cli import app

def commands(group, prefix=()):
    for name, command in group.commands.items():
        yield [*prefix, name]
        if hasattr(command, "commands"):
            yield from commands(command, (*prefix, name))

runner = CliRunner()
exits = {" ".join(args) or "uamp": runner.invoke(app, [*args, "--help"]).exit_code
         for args in ([], *commands(get_command(app)))}
for args in (["train", "--bogus"], ["train", "--steps", "many"], ["trian"], ["grid", "rn"]):
    exits[" ".join(args)] = runner.invoke(app, args).exit_code
print(json.dumps({"exits": exits, "loaded": sorted({m.split(".")[0] for m in sys.modules})}))
"""


def _heavy(modules: set[str]) -> list[str]:
    return sorted(m for m in modules if m in HEAVY)


def test_uamp_help_as_a_process_imports_no_heavy_library():
    run = subprocess.run([sys.executable, "-X", "importtime", "-m", "uamp.cli", "--help"], capture_output=True,
                         text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-2000:]
    assert "train" in run.stdout
    loaded = {line.split("|")[-1].strip().split(".")[0] for line in run.stderr.splitlines()
              if line.startswith("import time:") and "|" in line}
    assert "uamp" in loaded and "typer" in loaded  # the report is read right
    assert _heavy(loaded) == []


def test_every_commands_help_and_a_refused_option_import_no_heavy_library():
    run = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    data = json.loads(run.stdout.splitlines()[-1])
    exits = data["exits"]
    assert {"uamp", "train", "eval", "grid run", "bench learn", "intent train", "report", "tune"} <= set(exits)
    refused = ("train --bogus", "train --steps many", "trian", "grid rn")
    assert all(code == 0 for args, code in exits.items() if args not in refused), exits  # every --help
    assert [exits[a] for a in refused] == [2, 2, 2, 2]
    assert _heavy(set(data["loaded"])) == []


def test_a_mistyped_command_or_option_gets_a_did_you_mean():
    runner = CliRunner()
    result = runner.invoke(app, ["trian"])
    assert result.exit_code == 2 and "did you mean 'train'?" in result.output.lower()
    result = runner.invoke(app, ["grid", "rnu"])
    assert result.exit_code == 2 and "did you mean 'run'?" in result.output.lower()
    result = runner.invoke(app, ["train", "--stpes", "5"])
    assert result.exit_code == 2 and "--steps" in result.output
    result = runner.invoke(app, ["train", "-m", "rmapo"])  # a value: refused when the settings are built
    assert result.exit_code == 2 and "unknown method 'rmapo': did you mean 'rmappo'?" in result.output


def test_the_light_tables_agree_with_the_modules_that_use_them():
    """What the settings hold so that they import without torch is what the heavy modules hold."""
    import importlib

    from uamp.algos.ppo_config import UCVL_TARGET_NAMES
    from uamp.algos.ucvl import UCVL_TARGETS
    from uamp.cli.common import USER_ERRORS
    from uamp.cli.grid import RenderSettings
    from uamp.render import FPS

    assert tuple(UCVL_TARGETS) == UCVL_TARGET_NAMES
    assert RenderSettings().fps == FPS
    for module, name in USER_ERRORS:  # each one names an exception class where it is defined
        assert issubclass(getattr(importlib.import_module(module), name), Exception), (module, name)
