"""Ctrl-C during `uamp train` saves a checkpoint first, and `--resume` continues from it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import psutil
from typer.testing import CliRunner

from uamp.algos.checkpoint import load_checkpoint
from uamp.cli import app
from uamp.experiments.train import read_metrics

ARGS = ["--method", "ippo", "--steps", "100000", "--workers", "1", "--seed", "2", "--episodes-per-iteration", "2",
        "--eval-every", "0", "--length-m", "300", "--num-avs", "3"]


def test_ctrl_c_saves_a_checkpoint_and_resume_continues(tmp_path, sigint_default):
    run = tmp_path / "run"
    env = dict(os.environ, UAMP_CACHE_DIR=str(tmp_path / "cache"))
    proc = subprocess.Popen([sys.executable, "-m", "uamp.cli", "train", *ARGS, "--run-dir", str(run)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, preexec_fn=sigint_default)
    try:
        # Three rows: an iteration logs its row before it saves its checkpoint, so only the third
        # row says the second checkpoint is on disk (Ctrl-C in between keeps the first, and cuts
        # the log back to it).
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(read_metrics(run)) < 3:
            time.sleep(0.2)
        assert len(read_metrics(run)) >= 3, proc.stderr.read() if proc.poll() is not None else "no progress"
        children = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert "checkpoint of iteration" in err and "--resume" in err
    assert "Traceback" not in err
    psutil.wait_procs(children, timeout=10)
    assert not [c for c in children if c.is_running() and c.status() != psutil.STATUS_ZOMBIE]
    payload = load_checkpoint(run / "checkpoints" / "latest.pt")
    stopped_at = payload["iteration"]
    assert stopped_at >= 2 and len(read_metrics(run)) == stopped_at
    result = CliRunner().invoke(app, ["train", "--steps", str(payload["agent_steps"] + 1), "--resume", str(run)])
    assert result.exit_code == 0, result.output
    rows = read_metrics(run)
    assert [r["iteration"] for r in rows] == list(range(1, stopped_at + 2))
    assert "eval/R_success" in rows[-1]
    assert (run / "checkpoints" / "final.pt").exists()


def test_sigterm_saves_like_ctrl_c_and_prints_the_same_line_unwrapped(tmp_path, sigint_default):
    """`kill PID` (a scheduler, a container stopping) ended a run silently; now it ends as Ctrl-C does,
    exit code 143, with the resume command on one line even in a narrow log (COLUMNS=40)."""
    run = tmp_path / ("a-folder-with-a-long-name-" * 3) / "run"
    env = dict(os.environ, UAMP_CACHE_DIR=str(tmp_path / "cache"), COLUMNS="40")
    proc = subprocess.Popen([sys.executable, "-m", "uamp.cli", "train", *ARGS, "--run-dir", str(run)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, preexec_fn=sigint_default)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and len(read_metrics(run)) < 2:  # the first checkpoint is on disk
            time.sleep(0.2)
        assert len(read_metrics(run)) >= 2, proc.stderr.read() if proc.poll() is not None else "no progress"
        children = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert "Traceback" not in err
    stopped_at = load_checkpoint(run / "checkpoints" / "latest.pt")["iteration"]
    assert f"interrupted: checkpoint of iteration {stopped_at} saved; continue with: uamp train --resume {run}" \
        in err.splitlines(), err
    assert len(read_metrics(run)) == stopped_at
    psutil.wait_procs(children, timeout=10)
    assert not [c for c in children if c.is_running() and c.status() != psutil.STATUS_ZOMBIE]
