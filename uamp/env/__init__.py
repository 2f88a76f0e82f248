"""The PettingZoo environment over SUMO and the pure functions it computes with."""

from uamp.env.highway_env import EXITS, HighwayEnv

__all__ = ["EXITS", "HighwayEnv"]
