"""DRLR ablation: seeds × values of one PPO hyperparameter in ONE compiled call, learning curves.

``jax.jit(jax.vmap(train))`` over S·V runs: S seeds for each of V values of the chosen
hyperparameter (any ``PPOHParams`` field: lr, ent_coef, clip_eps, gamma, gae_lambda, vf_coef,
max_grad_norm, lr_end_frac). Writes a PNG of the learning curve (rollout-mean patch success of
the current pose, ``feasible``, against environment steps; mean ± one standard deviation over the
seeds per value) and a JSON of the raw curves next to it.

    /work/venv/bin/python experiments/ablate_drlr.py --param lr --values 1e-4,3e-4,1e-3 --seeds 4
    /work/venv/bin/python experiments/ablate_drlr.py --param ent_coef --values 0,0.01,0.05
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from hybgrax.grippers import get_gripper
from hybgrax.rl.env import make_env_params
from hybgrax.rl.masks import shape_bank
from hybgrax.rl.ppo import PPOConfig, make_train, stack_hparams


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--param", default="lr")
    ap.add_argument("--values", default="1e-4,3e-4,1e-3")
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--gripper", default="2f")
    ap.add_argument("--masks", type=int, default=1024)
    ap.add_argument("--updates", type=int, default=30)
    ap.add_argument("--num-envs", type=int, default=16)
    ap.add_argument("--num-steps", type=int, default=32)
    ap.add_argument("--embed", type=int, default=16)
    ap.add_argument("--hidden", type=int, default=64)
    ap.add_argument("--metric", default="feasible")
    ap.add_argument("--out", default="experiments/results/ablate_drlr_{param}.png")
    a = ap.parse_args()
    values = [float(v) for v in a.values.split(",")]
    if len(values) < 1 or a.seeds < 1:
        raise SystemExit("need at least one value and one seed")
    out = a.out.format(param=a.param)
    os.makedirs(os.path.dirname(out) or ".", exist_ok=True)

    params = make_env_params(shape_bank(jax.random.key(0), a.masks), get_gripper(a.gripper))
    cfg = PPOConfig(num_envs=a.num_envs, num_steps=a.num_steps, num_updates=a.updates,
                    update_epochs=2, num_minibatches=2,
                    net_kwargs=(("embed", a.embed), ("hidden", a.hidden)))
    hp, (n_values,) = stack_hparams(**{a.param: values})
    hp = jax.tree.map(lambda v: jnp.repeat(v, a.seeds), hp)  # (V*S,), value-major
    keys = jnp.tile(jax.random.split(jax.random.key(0), a.seeds), n_values)  # same seeds per value
    train = jax.jit(jax.vmap(make_train(cfg), in_axes=(0, 0, None)))
    t = time.perf_counter()
    compiled = train.lower(keys, hp, params).compile()
    compile_s = time.perf_counter() - t
    t = time.perf_counter()
    _, metrics = compiled(keys, hp, params)
    curves = np.asarray(metrics[a.metric]).reshape(n_values, a.seeds, a.updates)
    wall = time.perf_counter() - t
    steps = np.arange(1, a.updates + 1) * cfg.steps_per_update
    total = n_values * a.seeds * a.updates * cfg.steps_per_update
    print(f"{n_values} values × {a.seeds} seeds = {n_values * a.seeds} runs in one call: "
          f"compile {compile_s:.1f} s, run {wall:.1f} s, {total / wall:.0f} env steps/s")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    for v, c in zip(values, curves):
        mean, sd = c.mean(axis=0), c.std(axis=0)
        ax.plot(steps, mean, label=f"{a.param} = {v:g}")
        ax.fill_between(steps, mean - sd, mean + sd, alpha=0.25)
        print(f"  {a.param}={v:g}: {a.metric} first {c[:, 0].mean():.3f} → last "
              f"{c[:, -3:].mean():.3f} (±{c[:, -3:].mean(axis=1).std():.3f} over seeds)")
    ax.set_xlabel("environment steps per run")
    ax.set_ylabel(f"{a.metric} (rollout mean)")
    ax.set_title(f"DRLR PPO, {a.gripper}: {a.seeds} seeds per value, mean ± sd")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    with open(os.path.splitext(out)[0] + ".json", "w") as f:
        json.dump({"param": a.param, "values": values, "seeds": a.seeds, "metric": a.metric,
                   "steps": steps.tolist(), "curves": curves.tolist(),
                   "config": vars(a), "compile_s": compile_s, "run_s": wall}, f)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
