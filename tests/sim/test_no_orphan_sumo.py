"""Ctrl-C (SIGINT) in a process driving a TraCI env leaves no SUMO process behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import psutil

SCRIPT = textwrap.dedent("""
    import sys, uamp
    env = uamp.make_env("3lane", backend="traci", length_m=300, num_avs=3, warmup_s=20,
                        max_episode_s=60, av_window_s=30)
    env.reset(seed=0)
    print("ready", flush=True)
    while True:  # until interrupted
        if not env.agents:
            env.reset()
        env.step({a: 0 for a in env.agents})
""")


def test_sigint_closes_the_traci_sumo_child(tmp_path, sigint_default):
    env = dict(os.environ, UAMP_CACHE_DIR=str(tmp_path))
    # stderr goes to a file: SUMO inherits the pipes, and reading a pipe to its end would
    # wait for an orphaned SUMO forever instead of failing the test.
    err_path = tmp_path / "stderr.txt"
    err_file = open(err_path, "w")
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT], stdout=subprocess.PIPE, stderr=err_file,
                            text=True, env=env, preexec_fn=sigint_default)
    sumo: list[psutil.Process] = []
    try:
        lines = []  # TraCI may print "Retrying in 1 seconds" while SUMO starts
        while not lines or lines[-1] != "ready":
            line = proc.stdout.readline()
            assert line, f"the script ended before it was ready: {err_path.read_text()}"
            lines.append(line.strip())
        sumo = [p for p in psutil.Process(proc.pid).children(recursive=True) if "sumo" in p.name().lower()]
        assert len(sumo) == 1, sumo
        time.sleep(0.3)
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=30)
        assert proc.returncode != 0  # it was interrupted, not finished
        assert "KeyboardInterrupt" in err_path.read_text()
        sumo[0].wait(timeout=10)  # raises psutil.TimeoutExpired if SUMO outlived its parent
        assert not sumo[0].is_running()
    finally:
        if proc.poll() is None:
            proc.kill()
        err_file.close()
        for p in sumo:  # never leave a SUMO behind, even when the test fails
            if p.is_running():
                p.kill()
