"""Learning methods as registry entries of the one PPO loop (STYLE.md: variants by composition).

A :class:`Variant` names the parts a method supplies: what its critic sees,
whether its networks are recurrent, how its value head is trained, and the TD
target that feeds GAE. ``ippo`` and ``rmappo`` are the paper's MARL baselines
(appendix "Baseline Details"); the paper's own method and its ablations are
later entries of the same table, not copies of the loop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from uamp.algos.augment import PREDICTOR_AUGMENTATIONS
from uamp.algos.ppo_core import TDTarget, standard_td_target


@dataclass(frozen=True)
class Variant:
    """The parts of one learning method."""

    name: str
    centralized_critic: bool
    """critic input: the env's global ``state()`` with the agent's own observation
    (agent-specific global state, as in MAPPO), else the local observation only"""
    recurrent: bool
    """GRU actor and critic (rMAPPO), else MLPs"""
    value_norm: bool
    """running normalisation of value targets (MAPPO's ValueNorm)"""
    huber_delta: float | None
    """Huber value loss with this delta, else squared error"""
    value_clip_eps: float | None
    """clip value updates around the rollout's values, else no value clipping"""
    td_target: TDTarget = field(default=standard_td_target)
    """the TD target y_t whose errors feed GAE"""
    augment: str = "none"
    """what the observation carries beyond the shared base (uamp.algos.augment)"""
    ucvl: bool = False
    """uncertainty-calibrated value learning: the TD target is PPOConfig.ucvl_target over
    counterfactual next observations (uamp.algos.ucvl); needs the predictor and a local critic"""
    description: str = ""

    def __post_init__(self) -> None:
        if self.ucvl and not self.uses_predictor:
            raise ValueError(f"{self.name}: UCVL needs the intent predictor (augment in {PREDICTOR_AUGMENTATIONS})")
        if self.ucvl and (self.centralized_critic or self.recurrent):
            raise ValueError(f"{self.name}: UCVL evaluates the critic on counterfactual local observations, "
                             "so the critic must be decentralised and feed-forward")

    @property
    def uses_predictor(self) -> bool:
        """the rollouts run (and train) the learned intent predictor"""
        return self.augment in PREDICTOR_AUGMENTATIONS

    def critic_dim(self, obs_dim: int, state_dim: int) -> int:
        return obs_dim + state_dim if self.centralized_critic else obs_dim + 1

    def critic_inputs(self, obs: np.ndarray, state: np.ndarray | None, progress: np.ndarray) -> np.ndarray:
        """Critic inputs ``[N, C]`` for ``N`` agents' observations ``[N, D]``, the global state
        ``[S]`` (centralised critics) and each agent's progress along the road ``[N]`` in [0, 1].

        A decentralised critic sees the observation and the progress: the return to go is
        mostly the reward of the road still ahead, which the paper's observation does not
        hold (a critic without it explained under 15% of the return variance), as in
        time-aware value functions (Pardo et al. 2018, "Time limits in reinforcement
        learning"). The policy never sees it. A centralised critic has every position in
        the state already."""
        if not self.centralized_critic:
            return np.concatenate([obs, np.asarray(progress, dtype=np.float32).reshape(-1, 1)], axis=1)
        return np.concatenate([np.broadcast_to(state, (obs.shape[0], state.shape[0])), obs], axis=1)


# Every variant learns its values as MAPPO's reference implementation does (value
# normalisation, Huber loss with delta 10, value clipping 0.2), so that methods differ
# only in what they study. Without value normalisation the returns (about 50 per trip)
# swamp the shared gradient clip: a first UAMP run explained 0-14% of the return variance.
VARIANTS: dict[str, Variant] = {
    # IPPO (de Witt et al. 2020): independent PPO learners with shared parameters,
    # decentralised critic on the local observation (as IPPO in MAPPO's reference code).
    "ippo": Variant("ippo", centralized_critic=False, recurrent=False, value_norm=True, huber_delta=10.0,
                    value_clip_eps=0.2, description="independent PPO, decentralised critic"),
    # rMAPPO (Yu et al. 2022) with the reference implementation's defaults: recurrent
    # (GRU) actor and critic, centralised critic, value normalisation, Huber loss
    # (delta 10), value clipping (0.2), active masks (padding excluded from every loss).
    "rmappo": Variant("rmappo", centralized_critic=True, recurrent=True, value_norm=True, huber_delta=10.0,
                      value_clip_eps=0.2, description="recurrent MAPPO, centralised critic"),
    # P-DRL (Shi et al. 2025): physics-informed prediction of the neighbours fed to
    # DRL; here IPPO's learner with the deterministic IDM/MOBIL intents appended.
    "pdrl": Variant("pdrl", centralized_critic=False, recurrent=False, value_norm=True, huber_delta=10.0,
                    value_clip_eps=0.2, augment="physics",
                    description="IPPO with physics-based (IDM/MOBIL) neighbour intents in the observation"),
    # MAPPO-PIS (Guo et al. 2024): MAPPO (centralised critic, value normalisation, Huber
    # loss, value clipping; feed-forward as MAPPO's default) whose AVs share their intended
    # manoeuvre with AV neighbours; HDV intents enter as the predictor's most probable one.
    "mappo-pis": Variant("mappo-pis", centralized_critic=True, recurrent=False, value_norm=True, huber_delta=10.0,
                         value_clip_eps=0.2, augment="pis",
                         description="MAPPO with intent sharing among AVs and deterministic HDV intents"),
    # UAMP (the paper): the predictor's distributions in the observation (eq. 9), PPO with
    # the uncertainty-calibrated TD target (eq. 13) on a critic V(ô_t) of the local
    # augmented observation.
    "uamp": Variant("uamp", centralized_critic=False, recurrent=False, value_norm=True, huber_delta=10.0,
                    value_clip_eps=0.2, augment="intent", ucvl=True,
                    description="intent distributions in the observation, uncertainty-calibrated values"),
    # Ablations (paper, "Ablation Study").
    "uamp-no-intent": Variant("uamp-no-intent", centralized_critic=False, recurrent=False, value_norm=True,
                              huber_delta=10.0, value_clip_eps=0.2, augment="intent-hidden", ucvl=True,
                              description="UAMP without intent prediction in the observation (UCVL kept)"),
    "uamp-no-ucvl": Variant("uamp-no-ucvl", centralized_critic=False, recurrent=False, value_norm=True,
                            huber_delta=10.0, value_clip_eps=0.2, augment="intent",
                            description="UAMP with the standard TD target (intent distributions kept)"),
}
