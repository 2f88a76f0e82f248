"""Method names (DESIGN.md section 8) and how to build each method's policy."""

from __future__ import annotations

from pathlib import Path

from uamp.algos.policy import Policy
from uamp.config import EnvConfig

METHODS: tuple[str, ...] = ("mvcm", "idm", "random", "ippo", "rmappo", "pdrl", "mappo-pis", "uamp",
                            "uamp-no-intent", "uamp-no-ucvl")
"""Every method name the tool knows, rule-based first ('random' is a reference floor, not a paper method)."""
RULE_BASED_METHODS: tuple[str, ...] = ("mvcm", "idm", "random")
LEARNED_METHODS: tuple[str, ...] = tuple(m for m in METHODS if m not in RULE_BASED_METHODS)
PAPER_NAMES: dict[str, str] = {"mvcm": "MVCM", "idm": "IDM (SUMO)", "random": "Random", "ippo": "IPPO", "rmappo": "rMAPPO",
                               "pdrl": "P-DRL", "mappo-pis": "MAPPO-PIS", "uamp": "UAMP",
                               "uamp-no-intent": "UAMP w/o intent", "uamp-no-ucvl": "UAMP w/o UCVL"}


class MethodError(ValueError):
    """A method name or checkpoint that cannot be used."""


def env_overrides_for(method: str) -> dict:
    """Env settings a method requires (applied by the evaluation harness)."""
    from uamp.algos.rule_based import RULE_BASED

    check_method(method)
    cls = RULE_BASED.get(method)
    return dict(cls.env_overrides) if cls is not None else {}


def check_method(method: str) -> None:
    if method not in METHODS:
        raise MethodError(f"unknown method {method!r}: one of {', '.join(METHODS)}")


def make_policy(method: str, env_config: EnvConfig, checkpoint: Path | None = None) -> Policy:
    """The policy of ``method`` for envs built from ``env_config``."""
    from uamp.algos.rule_based import RULE_BASED

    check_method(method)
    if method in RULE_BASED:
        if checkpoint is not None:
            raise MethodError(f"method {method!r} is rule-based and takes no checkpoint")
        return RULE_BASED[method](env_config)
    from uamp.algos.augment import augmented_obs_dim
    from uamp.algos.checkpoint import LearnedPolicy, learner_from_checkpoint, load_checkpoint
    from uamp.algos.variants import VARIANTS
    from uamp.env import features as F

    if checkpoint is None:
        raise MethodError(f"method {method!r} is a learning method: give a trained --checkpoint "
                          f"(from `uamp train --method {method}`)")
    sc = env_config.scenario
    learner = learner_from_checkpoint(load_checkpoint(Path(checkpoint)), method=method,
                                      obs_dim=augmented_obs_dim(VARIANTS[method].augment, env_config),
                                      state_dim=F.state_dim(sc.num_avs, sc.lanes, sc.length_m))
    return LearnedPolicy(learner, method, env_config)
