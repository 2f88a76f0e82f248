"""Where the env's time goes: CPU time per decision in each phase of a reset and a step
(``uamp bench env --phases``; docs/design.md, "Throughput").

The phases are the env's and the simulation's own methods, timed by wrapping them for the
duration of the measurement (and restored after), in CPU time (``time.process_time``), so that
other load on a shared machine inflates them less than it would wall time. A phase's time is its
own, without the phases it calls (observe without the intent labels it computes).
"""

from __future__ import annotations

import time
from contextlib import ExitStack, contextmanager
from typing import Any, Callable, Iterator

from uamp.algos.rule_based import MVCMPolicy
from uamp.config import EnvConfig
from uamp.env import HighwayEnv
from uamp.sim.highway import HighwaySim

PHASES: tuple[tuple[str, type, str], ...] = (
    ("sumo_start", HighwaySim, "__init__"),
    ("warm_up", HighwaySim, "warm_up"),
    ("sumo_steps", HighwaySim, "advance"),
    ("snapshot", HighwaySim, "snapshot"),
    ("observe", HighwayEnv, "_observe"),
    ("intent_labels", HighwayEnv, "_labels_since_last"),
)
"""(name, class, method): each phase of a reset or a step that is timed on its own"""
PHASE_TITLES: dict[str, str] = {
    "sumo_start": "SUMO start and the demand's vehicles",
    "warm_up": "warm-up before the first AV",
    "sumo_steps": "SUMO steps of the intervals, event counters",
    "snapshot": "snapshot of every vehicle",
    "observe": "observe: slots, density, time to collision, encoding, infos",
    "intent_labels": "observe: intent labels",
    "rest": "the rest of reset and step (actions, exits, rewards, infos)",
}
"""what each phase of :func:`env_phases` is, for tables"""


class _Clock:
    """Exclusive CPU time per phase: time spent in a phase's callees is the callees'."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = {}
        self._stack: list[list[Any]] = []  # [name, start, time of callees]

    def wrap(self, name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any, **kwargs: Any) -> Any:
            frame = [name, time.process_time(), 0.0]
            self._stack.append(frame)
            try:
                return fn(*args, **kwargs)
            finally:
                self._stack.pop()
                spent = time.process_time() - frame[1]
                self.totals[name] = self.totals.get(name, 0.0) + spent - frame[2]
                if self._stack:
                    self._stack[-1][2] += spent
        return timed


@contextmanager
def _wrapped(cls: type, method: str, clock: _Clock, name: str) -> Iterator[None]:
    original = cls.__dict__[method]
    setattr(cls, method, clock.wrap(name, original))
    try:
        yield
    finally:
        setattr(cls, method, original)


def env_phases(config: EnvConfig, *, episodes: int = 3, seed: int = 0) -> dict[str, Any]:
    """CPU time per decision [ms] of each phase over ``episodes`` episodes from traffic seed
    ``seed`` driven by MVCM (the policy's own time not counted), after one untimed episode that
    loads what the first one would (the compiled kernels), and the env's total."""
    env = HighwayEnv(config, seed=seed)
    policy = MVCMPolicy(config)

    def play(first: int, n: int) -> int:
        decisions = 0
        for ep in range(n):
            obs, infos = env.reset(seed=first + ep)
            policy.reset()
            while env.agents:
                live = env.agents
                actions = policy.act({a: obs[a] for a in live}, {a: infos[a] for a in live})
                decisions += 1
                obs, _, _, _, infos = env.step(actions)
        return decisions

    clock = _Clock()
    try:
        play(seed + episodes, 1)  # untimed: compiles or loads the kernels, warms the caches
        with ExitStack() as stack:
            for name, cls, method in PHASES:
                stack.enter_context(_wrapped(cls, method, clock, name))
            stack.enter_context(_wrapped(HighwayEnv, "reset", clock, "rest"))
            stack.enter_context(_wrapped(HighwayEnv, "step", clock, "rest"))
            decisions = play(seed, episodes)
    finally:
        env.close()
    per_decision = {name: clock.totals.get(name, 0.0) * 1e3 / max(decisions, 1)
                    for name in (*(p[0] for p in PHASES), "rest")}
    return {"decisions": decisions, "episodes": episodes, "ms_per_decision": per_decision,
            "total_ms_per_decision": sum(per_decision.values())}
