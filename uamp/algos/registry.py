"""Every method by name (docs/design.md, "Methods"), and how to build each method's policy.

A name is declared once, by the method itself: the rule-based policies of
:mod:`uamp.algos.rule_based` and the learning variants of
:mod:`uamp.algos.variants`; this module only gathers them.
"""

from __future__ import annotations

from pathlib import Path

from uamp.algos.checkpoint import LearnedPolicy, learner_from_checkpoint, load_checkpoint, observing_as_trained
from uamp.algos.policy import Policy
from uamp.algos.rule_based import RULE_BASED
from uamp.algos.variants import VARIANTS
from uamp.config import EnvConfig, did_you_mean
from uamp.env import features as F

RULE_BASED_METHODS: tuple[str, ...] = tuple(RULE_BASED)
"""the rule-based methods ('random' is a reference floor, not a paper method)"""
LEARNED_METHODS: tuple[str, ...] = tuple(VARIANTS)
METHODS: tuple[str, ...] = (*RULE_BASED_METHODS, *LEARNED_METHODS)
"""every method name the tool knows, rule-based first"""
PAPER_NAMES: dict[str, str] = {**{name: cls.paper_name for name, cls in RULE_BASED.items()},  # type: ignore[attr-defined]
                               **{name: v.paper_name for name, v in VARIANTS.items()}}
"""the name tables print for each method"""


class MethodError(ValueError):
    """A method name or checkpoint that cannot be used."""


def env_overrides_for(method: str) -> dict:
    """Env settings a method requires (applied by the evaluation harness)."""
    check_method(method)
    cls = RULE_BASED.get(method)
    return dict(cls.env_overrides) if cls is not None else {}  # type: ignore[attr-defined]


def check_method(method: str) -> None:
    if method not in METHODS:
        raise MethodError(f"unknown method {method!r}: {did_you_mean(method, METHODS)}one of {', '.join(METHODS)}")


def make_policy(method: str, env_config: EnvConfig, checkpoint: Path | None = None) -> Policy:
    """The policy of ``method`` for envs built from ``env_config``."""
    check_method(method)
    if method in RULE_BASED:
        if checkpoint is not None:
            raise MethodError(f"method {method!r} is rule-based and takes no checkpoint")
        return RULE_BASED[method](env_config)
    if checkpoint is None:
        raise MethodError(f"method {method!r} is a learning method: give a trained --checkpoint "
                          f"(from `uamp train --method {method}`)")
    payload = load_checkpoint(Path(checkpoint))
    env_config = observing_as_trained(env_config, payload)  # e.g. role gap features: the policy's own input
    sc = env_config.scenario
    learner = learner_from_checkpoint(payload, method=method,
                                      obs_dim=VARIANTS[method].obs_dim(env_config),
                                      state_dim=F.state_dim(sc.num_avs, sc.lanes, sc.length_m),
                                      neighbor_order=env_config.neighbor_order)
    return LearnedPolicy(learner, method, env_config)
