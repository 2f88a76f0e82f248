"""Shared fixtures: a per-session scenario cache, SUMO-leak guards, short scenarios, an episode runner, an SB3 sandbox.

libsumo is one simulation per process (docs/design.md, "One simulation per process"), so every test
closes its envs; ``no_leaked_sumo`` fails the test that leaves one open
(and closes it, so that the next test can start its own).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import psutil
import pytest

SMALL: dict[str, Any] = {
    "length_m": 300.0,
    "num_avs": 3,
    "warmup_s": 20.0,
    "max_episode_s": 60.0,
    "av_window_s": 30.0,
    "speed_limit_mps": 20.0,
    "hdv_speed_factor": 1.0,
    "hdv_speed_dev": 0.1,
}
"""A short scenario (about 40 decisions, well under a second on libsumo) for tests
whose point does not need a long road; all AVs depart in [20, 50) s. Its traffic
is the free-flow one (20 m/s limit, HDVs near it): the mechanics these tests
check do not depend on the operating point, and the calibrated traffic has
tests of its own (tests/scenarios/test_operating_point.py)."""


@pytest.fixture(scope="session", autouse=True)
def uamp_cache_dir(tmp_path_factory: pytest.TempPathFactory):
    """Built scenarios go to a per-session temporary folder, never to ~/.cache."""
    path = tmp_path_factory.mktemp("uamp-cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("UAMP_CACHE_DIR", str(path))
        yield path


@pytest.fixture(autouse=True)
def no_leaked_sumo():
    """Fail a test that leaves a SUMO session open; close it so later tests still run."""
    yield
    from uamp.sim import session

    leaked = [s for s in list(session._live_sessions) if not s.closed]
    for s in leaked:
        s.close()
    assert not leaked, f"test left {len(leaked)} SUMO session(s) open ({[s.backend for s in leaked]})"


@pytest.fixture
def sb3_sandbox():
    """For a test that trains with Stable-Baselines3: torch on one thread (a small MLP: more threads
    only contend), and afterwards torch's thread count and the global generators SB3's ``seed=``
    sets (Python's, numpy's, torch's) as they were, so that the tests after it see no change."""
    import random

    import torch

    threads, py_state, np_state = torch.get_num_threads(), random.getstate(), np.random.get_state()
    torch.set_num_threads(1)
    try:
        with torch.random.fork_rng():
            yield
    finally:
        torch.set_num_threads(threads)
        random.setstate(py_state)
        np.random.set_state(np_state)


@pytest.fixture
def small() -> dict[str, Any]:
    """Overrides of a short scenario (a fresh copy per test)."""
    return dict(SMALL)


def _sumo_children() -> list[str]:
    names = []
    for p in psutil.Process(os.getpid()).children(recursive=True):
        try:
            if "sumo" in p.name().lower():  # zombies count too: a closed session must reap its SUMO
                names.append(f"{p.name()}[{p.pid}]")
        except psutil.NoSuchProcess:
            pass
    return names


@pytest.fixture
def sumo_children() -> Callable[[], list[str]]:
    """A function listing the live child processes of this process whose name contains 'sumo'."""
    return _sumo_children


Policy = Callable[[str, dict, int], int]
"""(agent, its latest info, decision index) -> action"""


@dataclass
class Episode:
    """Everything a run of :func:`run_episode` saw; ``steps[t]`` is the t-th ``step`` return."""

    reset_obs: dict[str, np.ndarray]
    reset_infos: dict[str, dict]
    steps: list[tuple[dict, dict, dict, dict, dict]] = field(default_factory=list)
    actions: list[dict[str, int]] = field(default_factory=list)
    exits: dict[str, list[tuple[int, str]]] = field(default_factory=dict)
    """agent -> [(step index, exit)] for every info that carried an 'exit'"""
    revived: list[str] = field(default_factory=list)
    """agents seen in env.agents after their exit (must stay empty)"""

    def exit_of(self, agent: str) -> str | None:
        seen = self.exits.get(agent, [])
        return seen[0][1] if seen else None


def run_episode(env: Any, policy: Policy, seed: int | None = None, max_steps: int = 10_000,
                before_step: Callable[[Any, int], None] | None = None,
                after_step: Callable[[Any, int, tuple], None] | None = None,
                after_reset: Callable[[Any, dict, dict], None] | None = None) -> Episode:
    """Reset ``env`` and step it with ``policy`` until no agent is left; the env is not closed.

    The hooks see the env before each step, each step's return and the reset's return.
    """
    obs, infos = env.reset(seed=seed)
    ep = Episode(obs, infos)
    if after_reset is not None:
        after_reset(env, obs, infos)
    latest = dict(infos)
    gone: set[str] = set()
    for t in range(max_steps):
        if not env.agents:
            break
        actions = {a: int(policy(a, latest.get(a, {}), t)) for a in env.agents}
        if before_step is not None:
            before_step(env, t)
        out = env.step(actions)
        ep.actions.append(actions)
        ep.steps.append(out)
        _, _, _, _, step_infos = out
        for agent, info in step_infos.items():
            latest[agent] = info
            if "exit" in info:
                ep.exits.setdefault(agent, []).append((t, info["exit"]))
                gone.add(agent)
        ep.revived.extend(a for a in env.agents if a in gone)
        if after_step is not None:
            after_step(env, t, out)
    return ep


@pytest.fixture
def episode_runner() -> Callable[..., Episode]:
    """:func:`run_episode` (fixtures are how tests here share helpers: no packages under tests/)."""
    return run_episode


def masked_random_policy(seed: int) -> Policy:
    """Uniform over the actions ``action_mask`` allows, from its own seeded generator."""
    rng = np.random.default_rng(seed)

    def policy(agent: str, info: dict, t: int) -> int:
        mask = np.asarray(info.get("action_mask", np.ones(5)), dtype=bool)
        return int(rng.choice(np.flatnonzero(mask)))

    return policy


@pytest.fixture
def random_policy() -> Callable[[int], Policy]:
    """A factory of seeded, mask-respecting random policies."""
    return masked_random_policy



def _sigint_default() -> None:
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.fixture
def sigint_default() -> Callable[[], None]:
    """``preexec_fn`` for a child that a test interrupts: SIGINT back to its default action.

    A shell that starts a job in the background without job control (``nohup cmd &``)
    ignores SIGINT for it; the child inherits that and Python then installs no
    KeyboardInterrupt handler, so a test of Ctrl-C would hang instead of testing it.
    """
    return _sigint_default


class FileSystemFaults:
    """Writes under a folder fail as on a read-only or a full file system, with the OSError the
    system raises there: EROFS when a file or folder is created, renamed or removed, ENOSPC once
    a full folder's free bytes are written (part of the data lands, as on a real disk). Patched
    where every write of the tool goes through: ``open`` / ``io.open`` (pathlib), ``os.open``
    (tempfile), ``os.mkdir`` (``Path.mkdir``, ``os.makedirs``), ``os.replace``, ``os.rename``,
    ``os.unlink``. Tests run as root, so a folder chmod 0o555 would not stop a write."""

    WRITE_FLAGS = os.O_WRONLY | os.O_RDWR | os.O_CREAT | os.O_APPEND | os.O_TRUNC

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        import builtins
        import errno
        import io

        self._read_only: list[str] = []
        self._full: dict[str, list[int]] = {}  # folder -> [free bytes left]
        real_open, real_os_open = io.open, os.open
        real_mkdir, real_replace, real_rename, real_unlink = os.mkdir, os.replace, os.rename, os.unlink
        faults = self

        def refuse(path: Any) -> None:
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), os.fspath(path))

        class FullFile:
            def __init__(self, fh: Any, budget: list[int]) -> None:
                self._fh, self._budget = fh, budget

            def write(self, data: Any) -> int:
                if len(data) > self._budget[0]:
                    self._fh.write(data[: self._budget[0]])
                    self._budget[0] = 0
                    self._fh.flush()
                    raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # a write names no file
                self._budget[0] -= len(data)
                return self._fh.write(data)

            def __enter__(self) -> "FullFile":
                return self

            def __exit__(self, *exc: Any) -> None:
                self._fh.close()

            def __getattr__(self, name: str) -> Any:
                return getattr(self._fh, name)

        def fake_open(file: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
            writing = any(c in mode for c in "wax+")
            if writing and not isinstance(file, int) and faults._is_read_only(file):
                refuse(file)
            fh = real_open(file, mode, *args, **kwargs)
            budget = faults._budget(file) if writing and not isinstance(file, int) else None
            return FullFile(fh, budget) if budget is not None else fh

        def fake_os_open(path: Any, flags: int, *args: Any, **kwargs: Any) -> int:
            if flags & self.WRITE_FLAGS and faults._is_read_only(path):
                refuse(path)
            return real_os_open(path, flags, *args, **kwargs)

        def fake_mkdir(path: Any, *args: Any, **kwargs: Any) -> None:
            if faults._is_read_only(path):
                if os.path.lexists(path):  # what Linux answers first for an existing path
                    raise FileExistsError(errno.EEXIST, os.strerror(errno.EEXIST), os.fspath(path))
                refuse(path)
            real_mkdir(path, *args, **kwargs)

        def two_paths(real: Callable[..., Any]) -> Callable[..., Any]:
            def fake(src: Any, dst: Any, *args: Any, **kwargs: Any) -> Any:
                if faults._is_read_only(src) or faults._is_read_only(dst):
                    raise OSError(errno.EROFS, os.strerror(errno.EROFS), os.fspath(src), os.fspath(dst))
                return real(src, dst, *args, **kwargs)
            return fake

        def fake_unlink(path: Any, *args: Any, **kwargs: Any) -> None:
            if faults._is_read_only(path):
                refuse(path)
            real_unlink(path, *args, **kwargs)

        monkeypatch.setattr(io, "open", fake_open)
        monkeypatch.setattr(builtins, "open", fake_open)
        monkeypatch.setattr(os, "open", fake_os_open)
        monkeypatch.setattr(os, "mkdir", fake_mkdir)
        monkeypatch.setattr(os, "replace", two_paths(real_replace))
        monkeypatch.setattr(os, "rename", two_paths(real_rename))
        monkeypatch.setattr(os, "unlink", fake_unlink)

    def read_only(self, folder: Any) -> None:
        """Nothing under ``folder`` (which may not exist yet) can be created, changed or removed."""
        self._read_only.append(os.path.abspath(folder))

    def full(self, folder: Any, free_bytes: int = 0) -> None:
        """Files under ``folder`` take ``free_bytes`` more bytes in all, then ENOSPC."""
        self._full[os.path.abspath(folder)] = [free_bytes]

    @staticmethod
    def _under(path: Any, folder: str) -> bool:
        p = os.path.abspath(os.fsdecode(path))
        return p == folder or p.startswith(folder + os.sep)

    def _is_read_only(self, path: Any) -> bool:
        return any(self._under(path, f) for f in self._read_only)

    def _budget(self, path: Any) -> list[int] | None:
        return next((b for f, b in self._full.items() if self._under(path, f)), None)


@pytest.fixture
def fs_faults(monkeypatch: pytest.MonkeyPatch) -> FileSystemFaults:
    """:class:`FileSystemFaults`: make a folder read-only or full for one test."""
    return FileSystemFaults(monkeypatch)


@pytest.fixture
def saved_figures(monkeypatch) -> list:
    """The matplotlib figures the test saves, in order, each as it is saved (and still written)."""
    import matplotlib.figure

    saved: list = []
    original = matplotlib.figure.Figure.savefig
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig",
                        lambda fig, *a, **k: (saved.append(fig), original(fig, *a, **k))[1])
    return saved
