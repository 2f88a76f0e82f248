"""The PettingZoo environment over SUMO, its fixed-agent view, and the pure functions it computes with."""

from uamp.env.fixed_agents import FixedAgentsEnv
from uamp.env.highway_env import EXITS, HighwayEnv

__all__ = ["EXITS", "FixedAgentsEnv", "HighwayEnv"]
