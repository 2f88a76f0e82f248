"""TripRecorder against hand-written per-step infos: each trip holds exactly the speeds,
accelerations, exit and collision cause the infos gave (docs/design.md, "Definitions")."""

from __future__ import annotations

import math

from uamp.env.trips import TripRecorder
from uamp.metrics import Trip


def test_trips_are_the_infos_of_each_step_with_exit_and_cause():
    rec = TripRecorder()
    rec.reset({"av_0": {"ttc_s": 9.0}, "av_1": {"ttc_s": math.inf}})
    rec.step(["av_0", "av_1"], {"av_0": {"speed_mps": 12.5, "accel_mps2": 0.5, "ttc_s": 4.0},
                                "av_1": {"speed_mps": 20.0, "accel_mps2": 0.0, "ttc_s": math.inf}})
    rec.step(["av_0", "av_1"], {"av_0": {"speed_mps": 14.5, "accel_mps2": 2.0, "ttc_s": 6.0, "exit": "arrived"},
                                "av_1": {"speed_mps": 17.0, "accel_mps2": -3.0, "ttc_s": 0.7, "exit": "collided",
                                         "collision_cause": "struck-from-behind"},
                                "av_3": {"speed_mps": 19.0, "ttc_s": 2.5}})  # joined: observed, not acting
    rec.step(["av_3"], {"av_3": {"speed_mps": 18.0, "accel_mps2": -1.0, "ttc_s": 3.0, "exit": "collided",
                                 "collision_cause": "cut-in"}})
    trips = rec.trips(early_exits={"av_2": "collided", "av_4": "arrived"}, early_exit_causes={"av_2": "rear-end"})
    assert trips == [
        Trip("av_0", "arrived", (12.5, 14.5), (0.5, 2.0), min_ttc_s=4.0),
        Trip("av_1", "collided", (20.0, 17.0), (0.0, -3.0), min_ttc_s=0.7, collision_cause="struck-from-behind"),
        Trip("av_2", "collided", (), (), collision_cause="rear-end"),
        Trip("av_3", "collided", (18.0,), (-1.0,), min_ttc_s=2.5, collision_cause="cut-in"),
        Trip("av_4", "arrived", (), ()),
    ]


def test_an_early_collision_without_a_given_cause_has_none():
    rec = TripRecorder()
    rec.reset({})
    assert rec.trips(early_exits={"av_0": "collided"}) == [Trip("av_0", "collided", (), ())]
