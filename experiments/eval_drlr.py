"""Evaluate a DRLR policy on the held-out masks of a data set (the split ``train drlr`` used).

Prints patch success (DESIGN.md) before/after refinement (with the Q the policy was trained on,
``policy.json``'s ``q_params``) from perturbed weak labels
(σθ = 15°, σw = 6 px) and from uniform starts, with two controls: the trained policy's last pose
(instead of the best visited by Q on the observed mask) and an untrained policy with best-by-Q
selection (what search alone gives).

    /work/venv/bin/python experiments/eval_drlr.py --policy hybgrax/checkpoints/drlr/2f \\
        --data shapes --gripper 2f [--starts 4] [--seed 0]
    # a policy trained on a train-split patch set, on 2000 patches of the test split:
    python experiments/eval_drlr.py --policy hybgrax/checkpoints/drlr/3f-v1 \
        --data DATA/patches/test/3f-v1 --gripper 3f-v1 --all --max-masks 2000
"""

from __future__ import annotations

import argparse
import json
import time

import jax

from hybgrax.grippers import resolve_gripper
from hybgrax.rl.io import load_policy
from hybgrax.rl.recipe import evaluate_policy, load_masks, mask_env_params, split_env_params


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", required=True)
    ap.add_argument("--data", default="shapes")
    ap.add_argument("--gripper", required=True)
    ap.add_argument("--starts", type=int, default=4)
    ap.add_argument("--max-masks", type=int, default=None, help="the --max-masks of training")
    ap.add_argument("--all", action="store_true",
                    help="evaluate on every mask of --data (another split), not the held-out 10%%")
    ap.add_argument("--seed", type=int, default=0, help="the --seed of the training run")
    a = ap.parse_args()
    pol = load_policy(a.policy)
    spec = resolve_gripper(a.gripper)
    masks = load_masks(a.data, spec.name, seed=a.seed).subsample(a.max_masks)
    q = {"q_params": pol.q_params}  # the policy's own Q: its reward and its best-by-Q choice
    if a.all:
        test = mask_env_params(masks, spec, **q)
    else:
        _, test = split_env_params(masks, spec, seed=a.seed, **q)
    t = time.perf_counter()
    ev = evaluate_policy(pol.params, pol.network, test, jax.random.key(a.seed + 1), a.starts)
    print(json.dumps(ev, indent=2))
    for kind, r in ev.items():
        print(f"{kind:12s} n={r['n']}: before {100 * r['success_before']:.1f}% → refined "
              f"{100 * r['success_after']:.1f}% (last pose {100 * r['success_after_last_pose']:.1f}%,"
              f" untrained policy + best-by-Q {100 * r['success_after_untrained_policy']:.1f}%)")
    print(f"({time.perf_counter() - t:.1f} s)")


if __name__ == "__main__":
    main()
