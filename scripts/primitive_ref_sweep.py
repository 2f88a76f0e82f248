"""The tuning sweep of the primitive reference's knobs (docs/design.md, "The primitive reference").

Each setting is a JSON object of PrimitiveReferenceParams fields (``{}`` = the defaults); every
setting drives the same episodes. Tune on traffic seeds the results do not use (the defaults were
chosen on seeds 100 and 101; the reported figures are seed 7's).

    ./run python scripts/primitive_ref_sweep.py 3lane 100,101 20 '{}' '{"unseen_leader_speed_mps": 25}'
"""

from __future__ import annotations

import json
import sys
import time

from uamp.algos.primitive_reference import PrimitiveReferenceParams, PrimitiveReferencePolicy
from uamp.experiments.evaluate import evaluate_policies
from uamp.scenarios import env_config_for


def main(argv: list[str]) -> None:
    if len(argv) < 4:
        raise SystemExit(__doc__)
    scenario, seeds, episodes = argv[0], [int(s) for s in argv[1].split(",")], int(argv[2])
    config = env_config_for(scenario)
    print(f"{scenario}, seeds {seeds}, {episodes} episodes each")
    print("| setting | V_avg | T_travel | J_acc | R_success | return per trip | collisions by cause | "
          "lane changes (left, right) | s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for text in argv[3:]:
        start = time.perf_counter()
        policy = PrimitiveReferencePolicy(config, PrimitiveReferenceParams(**json.loads(text)))
        r = evaluate_policies({policy.name: policy}, config, episodes=episodes, seeds=seeds)[policy.name]
        causes = ", ".join(f"{k} {v}" for k, v in r["collision_causes"].items() if v) or "none"
        hist = r["action_histogram"]
        print(f"| `{text}` | {r['V_avg']:.2f} | {r['T_travel']:.2f} | {r['J_acc']:.2f} | {r['R_success']:.3f} | "
              f"{r['Return']:.2f} | "
              f"{causes} | {hist['left']}, {hist['right']} | {time.perf_counter() - start:.0f} |", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
