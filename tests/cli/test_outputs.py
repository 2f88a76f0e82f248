"""Every output path is checked before the work: one line, exit code 2, no SUMO started, nothing
left behind; and the paths and commands the command line prints are one line each to paste."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from typer.testing import CliRunner

import uamp.experiments.train as train_module
import uamp.sim.session as session
from uamp.cli import app
from uamp.cli.common import sigterm_as_interrupt

SMALL = ["--length-m", "300", "--num-avs", "3"]


@pytest.fixture
def no_sumo(monkeypatch) -> None:
    """Starting a SUMO session fails the test: the refusal must come before any."""
    def refuse(*_args, **_kwargs):
        raise AssertionError("a SUMO session was started")

    monkeypatch.setattr(session.SumoSession, "__init__", refuse)


def _cases(tmp: Path) -> dict[str, tuple[list[str], str]]:
    """(arguments, the start of the one line) of outputs that cannot be written."""
    (tmp / "file").write_text("x")
    (tmp / "folder").mkdir()
    return {
        "eval --json under /proc": (["eval", "-m", "mvcm", *SMALL, "--json", "/proc/nonexistent/x.json"],
                                    "cannot write /proc/nonexistent/x.json (--json): /proc/nonexistent cannot be "
                                    "made (No such file or directory)"),
        "eval --json under a file": (["eval", "-m", "mvcm", *SMALL, "--json", str(tmp / "file" / "x.json")],
                                     f"cannot write {tmp / 'file' / 'x.json'} (--json): {tmp / 'file'} is a file, "
                                     f"not a folder"),
        "eval --json a folder": (["eval", "-m", "mvcm", *SMALL, "--json", str(tmp / "folder")],
                                 f"cannot write {tmp / 'folder'} (--json): it is a directory"),
        "eval --trace": (["eval", "-m", "mvcm", *SMALL, "--trace", "/proc/t.jsonl"],
                         "cannot write /proc/t.jsonl (--trace): /proc takes no new file"),
        "scenario --write-routes": (["scenario", *SMALL, "--write-routes", str(tmp / "file" / "d.rou.xml")],
                                    f"cannot write {tmp / 'file' / 'd.rou.xml'} (--write-routes)"),
        "train --run-dir": (["train", *SMALL, "--run-dir", str(tmp / "file")],
                            f"cannot write {tmp / 'file'} (--run-dir): it is a file; a folder is needed there"),
        "grid run --store": (["grid", "run", "demo", "--store", "/proc/store"],
                             "cannot write /proc/store (--store): /proc/store cannot be made"),
        "render --out": (["render", "-m", "mvcm", "--out", str(tmp / "file")],
                         f"cannot write {tmp / 'file'} (--out): it is a file"),
        "tune --json": (["tune", "-o", str(tmp / "search"), "--json", "/proc/t.json"],
                        "cannot write /proc/t.json (--json)"),
        "bench learn --store": (["bench", "learn", "--store", str(tmp / "file" / "store")],
                                f"cannot write {tmp / 'file' / 'store'} (--store)"),
        "intent record --out": (["intent", "record", "--out", "/proc/x.npz"], "cannot write /proc/x.npz (--out)"),
    }


@pytest.mark.parametrize("case", ["eval --json under /proc", "eval --json under a file", "eval --json a folder",
                                  "eval --trace", "scenario --write-routes", "train --run-dir", "grid run --store",
                                  "render --out", "tune --json", "bench learn --store", "intent record --out"])
def test_an_output_that_cannot_be_written_is_refused_before_any_sumo_starts(case, tmp_path, no_sumo, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args, line = _cases(tmp_path)[case]
    before = sorted(p.name for p in tmp_path.rglob("*"))
    t0 = time.monotonic()
    result = CliRunner().invoke(app, args)
    assert time.monotonic() - t0 < 2.0
    assert result.exit_code == 2, result.output
    assert result.output.strip().startswith(f"error: {line}"), result.output
    assert len(result.output.strip().splitlines()) == 1 and "Traceback" not in result.output
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # the check left nothing


def test_the_default_run_folder_is_checked_too(tmp_path, no_sumo, monkeypatch):
    monkeypatch.chdir(tmp_path)
    Path("runs").write_text("not a folder")
    result = CliRunner().invoke(app, ["train", "-m", "ippo", *SMALL])
    assert result.exit_code == 2
    assert result.output.strip() == "error: cannot write runs/ippo-3lane-s0 (--run-dir): runs is a file, not a folder"


def test_a_refused_output_as_a_process_is_quick_and_starts_no_sumo():
    """As the user runs it: within 2 s, and without importing libsumo (or torch)."""
    t0 = time.monotonic()
    run = subprocess.run([sys.executable, "-X", "importtime", "-m", "uamp.cli", "eval", "-m", "mvcm", "--json",
                          "/proc/nonexistent/x.json"], capture_output=True, text=True, timeout=60)
    wall = time.monotonic() - t0
    errors = [line for line in run.stderr.splitlines() if not line.startswith("import time:")]
    loaded = {line.split("|")[-1].strip().split(".")[0] for line in run.stderr.splitlines() if "|" in line}
    assert run.returncode == 2 and errors == ["error: cannot write /proc/nonexistent/x.json (--json): "
                                              "/proc/nonexistent cannot be made (No such file or directory)"]
    assert not {"libsumo", "traci", "torch"} & loaded
    assert wall < 2.0 * (1 + (os.getloadavg()[0] > 2))  # a loaded shared machine gets twice the time


def test_the_resume_command_printed_after_an_interruption_is_one_line_at_a_narrow_terminal(tmp_path, monkeypatch):
    """Rich wrapped it at the terminal's width (80 columns in a log), so it could not be pasted."""
    run_dir = tmp_path / ("a-long-folder-name-" * 4) / "run with a space"

    class Interrupted:
        def __init__(self, config, folder):
            self.config, self.agent_steps, self.saved_iteration = config, 0, 3
            self.on_episode = None

        def run(self, progress=None):
            raise KeyboardInterrupt

    monkeypatch.setattr(train_module, "Trainer", Interrupted)
    result = CliRunner().invoke(app, ["train", "-m", "ippo", *SMALL, "--run-dir", str(run_dir)],
                                env={"COLUMNS": "40"})
    assert result.exit_code == 130, result.output
    lines = result.output.splitlines()
    resume = f"uamp train --resume '{run_dir}'"  # quoted for a shell: the folder holds a space
    assert f"interrupted: checkpoint of iteration 3 saved; continue with: {resume}" in lines, result.output
    assert any(line.startswith(f"run folder: {run_dir}  (tensorboard --logdir ") for line in lines), result.output


def test_sigterm_raises_keyboard_interrupt_in_the_block_and_the_handler_comes_back():
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt):
        with sigterm_as_interrupt() as stop:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler interrupts this
    assert stop.exit_code == 143
    assert signal.getsignal(signal.SIGTERM) is before
    with sigterm_as_interrupt() as quiet:
        pass
    assert quiet.exit_code == 130 and signal.getsignal(signal.SIGTERM) is before
