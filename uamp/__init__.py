"""UAMP: uncertainty-aware motion planning for autonomous vehicles in mixed traffic, on SUMO.

The Python API: :func:`make_env` (the PettingZoo env of a scenario), :func:`train` and
:func:`evaluate` (``uamp train`` and ``uamp eval`` from Python, :mod:`uamp.api`).
Importing it registers the Gymnasium ids of :data:`GYMNASIUM_IDS`, so that
``gymnasium.make("uamp/3lane-v0")`` builds the single-agent view (:mod:`uamp.single_agent`).
"""

from __future__ import annotations

from typing import Any

from gymnasium.envs.registration import register, registry

from uamp.scenarios import DEFAULT_PRESET

__version__ = "0.1.0"

GYMNASIUM_IDS: dict[str, str] = {"uamp/2lane-v0": "2lane", "uamp/3lane-v0": "3lane", "uamp/4lane-v0": "4lane"}
"""Gymnasium id -> scenario preset of the single-agent view (``gymnasium.make(id, **overrides)``)"""
SINGLE_AGENT_ENTRY_POINT = "uamp.single_agent:SingleAgentEnv"
"""what the ids build, as a string: Gymnasium imports it (with SUMO's and the policies' modules) on make"""


def _register_gymnasium_ids() -> None:
    """Register every id of GYMNASIUM_IDS with Gymnasium (once: importing uamp again adds nothing)."""
    for env_id, preset in GYMNASIUM_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=SINGLE_AGENT_ENTRY_POINT, kwargs={"scenario": preset})


_register_gymnasium_ids()


def make_env(scenario: str = DEFAULT_PRESET, seed: int | None = None, render_mode: str | None = None,
             **overrides: Any):
    """The PettingZoo ``ParallelEnv`` of a scenario preset (``2lane``, ``3lane``, ``4lane``).

    ``overrides`` are scenario or env config fields (``lanes``, ``length_m``,
    ``density_vph``, ``num_avs``, ``style_mix``, ``backend``, ...) or
    ``reward.<term>`` weights; bad values raise :class:`uamp.config.ConfigError`
    naming the field, before any SUMO is started. ``render_mode`` is Gymnasium's:
    ``"rgb_array"`` (``env.render()`` returns the road as an image) or ``"human"`` (sumo-gui).
    """
    # Imported here, not at the top: `import uamp` stays light (no SUMO, no torch) until an env is made.
    from uamp.env import HighwayEnv
    from uamp.scenarios import env_config_for

    return HighwayEnv(env_config_for(scenario, overrides), seed=seed, render_mode=render_mode)


_API = ("train", "evaluate", "TrainResult")
"""names of :mod:`uamp.api`, loaded on first use"""


def __getattr__(name: str) -> Any:
    if name in _API:
        # Imported on first use, not at the top: `import uamp` stays light (no torch) until one is used.
        import uamp.api as api

        return getattr(api, name)
    raise AttributeError(f"module 'uamp' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])


__all__ = ["GYMNASIUM_IDS", "TrainResult", "__version__", "evaluate", "make_env", "train"]
