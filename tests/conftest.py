"""Shared fixtures: a per-session scenario cache, SUMO-leak guards, short scenarios and an episode runner.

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
