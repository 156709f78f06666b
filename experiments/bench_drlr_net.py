"""Which policy network for DRLR? Time a PPO-like gradient step inside and outside ``lax.scan``.

PPO's update runs its minibatch gradient steps inside ``lax.scan`` (the whole training is one
compiled loop). On this CPU, XLA's gradient of ``nn.Conv`` is much slower inside a scan than
outside; a patchify network written as reshape + Dense is not. This script measures both on
the same batch and prints ms per gradient step and the inside/outside ratio.

    /work/venv/bin/python experiments/bench_drlr_net.py [--batch 256] [--steps 8] [--reps 3]
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import optax

from hybgrax.rl.networks import count_params, make_network


def _loss(net, params, obs, actions, targets):
    logits, value = net.apply(params, obs)
    logp = jax.nn.log_softmax(logits)
    pg = -jnp.take_along_axis(logp, actions[:, None], axis=1).mean()
    return pg + 0.5 * jnp.mean((value - targets) ** 2)


def bench(name: str, batch: int, steps: int, reps: int) -> dict:
    net = make_network(name)
    key = jax.random.key(0)
    obs = jax.random.randint(key, (steps, batch, 64, 64, 3), 0, 4).astype(jnp.uint8)
    actions = jax.random.randint(key, (steps, batch), 0, 4)
    targets = jax.random.normal(key, (steps, batch))
    params = net.init(key, obs[0])
    opt = optax.adam(1e-4)
    opt_state = opt.init(params)
    grad_fn = jax.grad(lambda p, o, a, t: _loss(net, p, o, a, t))

    def one(carry, xs):
        p, s = carry
        g = grad_fn(p, *xs)
        u, s = opt.update(g, s, p)
        return (optax.apply_updates(p, u), s), None

    @jax.jit
    def outside(p, s, o, a, t):  # a single step; called `steps` times from Python
        return one((p, s), (o, a, t))[0]

    @jax.jit
    def inside(p, s, o, a, t):
        return jax.lax.scan(one, (p, s), (o, a, t))[0]

    def run_outside():
        p, s = params, opt_state
        for i in range(steps):
            p, s = outside(p, s, obs[i], actions[i], targets[i])
        return jax.block_until_ready(p)

    def run_inside():
        return jax.block_until_ready(inside(params, opt_state, obs, actions, targets))

    out = {"net": name, "params": count_params(params)}
    for label, fn in (("outside", run_outside), ("inside", run_inside)):
        fn()  # compile
        best = min(_timed(fn) for _ in range(reps))
        out[label] = 1000 * best / steps
    return out


def _timed(fn) -> float:
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--steps", type=int, default=8)
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--nets", default="patch,conv")
    a = ap.parse_args()
    print(f"backend={jax.default_backend()} batch={a.batch} scan length={a.steps}")
    print(f"{'net':6s} {'params':>8s} {'outside ms':>11s} {'in scan ms':>11s} {'in/out':>7s}")
    for name in a.nets.split(","):
        r = bench(name, a.batch, a.steps, a.reps)
        print(f"{r['net']:6s} {r['params']:8d} {r['outside']:11.1f} {r['inside']:11.1f} "
              f"{r['inside'] / r['outside']:7.2f}")


if __name__ == "__main__":
    main()
