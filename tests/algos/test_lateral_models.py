"""What the models make of the lateral features: P-DRL's physics predicts a lane change
under way, and f's successors carry the lateral features (its assumption 10). Hand-built
observations on 3 lanes, 20 m/s, R = 100 m, K = 8."""

from __future__ import annotations

import numpy as np

from uamp.algos.counterfactual import counterfactual_transition, transition_kwargs
from uamp.algos.physics_prediction import predicted_labels
from uamp.config import EnvConfig, ScenarioConfig
from uamp.env import features as F
from uamp.primitives import Primitive

CFG = EnvConfig(scenario=ScenarioConfig(speed_limit_mps=20.0), lateral_obs=True)
K = CFG.max_neighbors
LAYOUT = F.ObservationLayout.for_env(CFG)


def observe(dlat_m: float, vlat_mps: float, blinker: int) -> np.ndarray:
    """Ego on lane 1 at 15 m/s; one HDV on lane 0, 40 m ahead, at 15 m/s, with the given
    lateral offset, lateral speed and blinker; the other slots empty."""
    present = np.zeros((1, K), bool)
    present[0, 0] = True
    z = np.zeros((1, K))
    one = lambda v: np.where(present, v, 0.0)  # noqa: E731
    return LAYOUT.encode(ego_speed_mps=np.array([15.0]), ego_accel_mps2=np.array([0.0]), ego_lane=np.array([1]),
                         density=np.array([0.1]), present=present, dx_m=one(40.0), dlane=one(-1).astype(int),
                         dspeed_mps=z, daccel_mps2=z, lane=np.zeros((1, K), int), is_av=np.zeros((1, K), bool),
                         dlat_m=one(dlat_m), vlat_mps=one(vlat_mps), blinker=one(blinker).astype(int))


def test_physics_predicts_a_lane_change_under_way_and_only_that():
    # 1.0 m left of its centre, moving left at 0.8 m/s: 1.8 m after one second, past the
    # 1.6 m where SUMO switches its lane index -> left.
    assert predicted_labels(observe(1.0, 0.8, 1), CFG)[0, 0] == Primitive.LEFT
    # The same offset but 0.4 m/s: 1.4 m after one second, still on its lane.
    assert predicted_labels(observe(1.0, 0.4, 1), CFG)[0, 0] != Primitive.LEFT
    # Moving back to its centre (the second half of a change that switched already): no change.
    assert predicted_labels(observe(1.0, -0.8, -1), CFG)[0, 0] not in (Primitive.LEFT, Primitive.RIGHT)
    # Right: -1.2 m moving right at 0.8 m/s reaches -2.0 m.
    assert predicted_labels(observe(-1.2, -0.8, -1), CFG)[0, 0] == Primitive.RIGHT


def test_f_holds_the_lateral_features_and_ends_a_predicted_lane_change_on_the_new_centre():
    obs = observe(-0.9, -0.8, -1)
    kw = transition_kwargs(CFG)
    assert kw["lateral"] is True
    joint = np.zeros((1, 2, K), dtype=np.int64)
    joint[0, 1, 0] = Primitive.LEFT  # sample 0: the HDV keeps; sample 1: it changes to lane 1
    cf = counterfactual_transition(obs, np.array([Primitive.KEEP]), joint, **kw)
    succ = LAYOUT.decode(cf.obs[0])
    kept, changed = (int(np.flatnonzero(cf.source_slot[0, i] == 0)[0]) for i in (0, 1))
    assert succ.lane[0, kept] == 0 and succ.lane[1, changed] == 1
    assert np.isclose(succ.dlat_m[0, kept], -0.9, atol=1e-6) and np.isclose(succ.vlat_mps[0, kept], -0.8, atol=1e-6)
    assert succ.blinker[0, kept] == -1
    assert succ.dlat_m[1, changed] == 0.0 and succ.vlat_mps[1, changed] == 0.0 and succ.blinker[1, changed] == 0
    assert cf.obs.shape[-1] == LAYOUT.dim == 4 + 10 * K
