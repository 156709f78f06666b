"""Latency of the models on this machine, batch 1 (issue 5, item 7).

* GAdaNext coarse-to-fine per patch (``hybgrax.models.inference.predict_pose``: trunk once, 108 coarse
  candidates, 2 × 50 fine at the default clearance 5; 2 × 25 at clearance 0, the paper's
  argmax), beside scoring the whole training grid (396 candidates) with the same network, and
  the batched throughput.
* The paper's GAdaNext (``arch="paper"``, the whole network per candidate), coarse-to-fine,
  beside the default.
* GR-ConvNet per 224×224 image (``hybgrax.models.inference.localize``: network + post-processing) at
  the default width C = 8, at C = 16 and at the original's C = 32; and its forward pass with
  the two full-resolution 9×9 layers computed on 2×2 pixel blocks (``blocked_conv``) and the
  two stride-2 transposed convolutions by phases (``subpixel_conv_transpose``), the default,
  beside plain ``nn.Conv`` / ``nn.ConvTranspose``, interleaved in one run.

Weights are random: latency does not depend on them. Every figure is the median of ``--reps``
timed calls after a warm-up call (compilation excluded). Targets (issue 5): GAdaNext ≤ 20 ms
per patch, GR-ConvNet ≤ 50 ms per image on the 2-core CPU.

    python experiments/bench_models.py [--reps 30] [--gripper 3f-v1]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import jax
import jax.numpy as jnp
import numpy as np


def _median_ms(fn, reps):
    jax.block_until_ready(fn())
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        jax.block_until_ready(fn())
        ts.append(time.perf_counter() - t)
    return 1000 * float(np.median(ts))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=30)
    ap.add_argument("--gripper", default="3f-v1")
    ap.add_argument("--batch", type=int, default=32, help="batch for the throughput line")
    args = ap.parse_args()

    from hybgrax import get_gripper, training_grid
    from hybgrax.models.gadanext import GAdaNext, GAdaNextConfig, count_params
    from hybgrax.models.grconvnet import GRConvNet, GRConvNetConfig
    from hybgrax.models.inference import candidate_masks, localize, predict_pose

    spec = get_gripper(args.gripper)
    rng = np.random.default_rng(0)
    res = {"device": str(jax.devices()[0]), "cpus": os.cpu_count(), "gripper": spec.name}

    cfg = GAdaNextConfig()
    m = GAdaNext(cfg)
    v = jax.jit(m.init)(jax.random.key(0, impl="rbg"), jnp.zeros((1, 64, 64, 3), jnp.uint8),
                        jnp.zeros((1, 64, 64)), jnp.zeros((1, 1, 64, 64)))
    params = v["params"]
    res["gadanext_params"] = count_params(params)
    rgb = rng.integers(0, 255, (args.batch, 64, 64, 3), dtype=np.uint8)
    depth = rng.uniform(0.55, 0.6, (args.batch, 64, 64)).astype(np.float32)
    res["gadanext_c2f_ms_per_patch"] = _median_ms(
        lambda: predict_pose(params, rgb[0], depth[0], spec, config=cfg).theta, args.reps)
    res["gadanext_c2f_clearance0_ms_per_patch"] = _median_ms(
        lambda: predict_pose(params, rgb[0], depth[0], spec, config=cfg, clearance=0).theta,
        args.reps)
    th, wd = training_grid(spec).flat()
    full_masks = candidate_masks(spec, th, wd)[None]
    full = jax.jit(lambda p, r, d, mk: jnp.argmax(m.apply({"params": p}, r, d, mk), axis=-1))
    res["gadanext_full_grid_ms_per_patch"] = _median_ms(
        lambda: full(params, rgb[:1], depth[:1], full_masks), args.reps)
    res["gadanext_full_grid_candidates"] = int(th.shape[0])
    res["gadanext_c2f_ms_per_patch_batched"] = _median_ms(
        lambda: predict_pose(params, rgb, depth, spec, config=cfg).theta,
        max(3, args.reps // 5)) / args.batch

    # the paper's architecture (arch="paper": the whole network per candidate), side by side
    pcfg = GAdaNextConfig(arch="paper")
    pm = GAdaNext(pcfg)
    pparams = jax.jit(pm.init)(jax.random.key(0, impl="rbg"), jnp.zeros((1, 64, 64, 3),
                               jnp.uint8), jnp.zeros((1, 64, 64)), jnp.zeros((1, 1, 64, 64)))[
        "params"]
    res["gadanext_paper_params"] = count_params(pparams)
    res["gadanext_paper_c2f_ms_per_patch"] = _median_ms(
        lambda: predict_pose(pparams, rgb[0], depth[0], spec, config=pcfg).theta,
        max(3, args.reps // 3))

    img = rng.integers(0, 255, (224, 224, 3), dtype=np.uint8)
    dimg = rng.uniform(0.5, 0.7, (224, 224)).astype(np.float32)
    for c in (8, 16, 32):
        g = GRConvNet(GRConvNetConfig(channels=c))
        gv = jax.jit(g.init)(jax.random.key(0, impl="rbg"), jnp.zeros((1, 224, 224, 3)),
                             jnp.zeros((1, 224, 224)))
        res[f"grconvnet_c{c}_ms_per_image"] = _median_ms(
            lambda: localize(gv, img, dimg, n=1).x, args.reps)
        res[f"grconvnet_c{c}_params"] = count_params(gv["params"])
    plain = GRConvNet(GRConvNetConfig(channels=8), blocked=False)  # plain flax layers
    gv = jax.jit(plain.init)(jax.random.key(0, impl="rbg"), jnp.zeros((1, 224, 224, 3)),
                             jnp.zeros((1, 224, 224)))
    fwd = {name: jax.jit(lambda v, r, d, net=net: net.apply(v, r, d, train=False))
           for name, net in (("blocked", GRConvNet(GRConvNetConfig(channels=8))), ("plain", plain))}
    r, d = jnp.asarray(img)[None], jnp.asarray(dimg)[None]
    for name in ("blocked", "plain", "blocked", "plain"):  # interleaved: the same machine load
        ms = _median_ms(lambda: fwd[name](gv, r, d)["quality"], args.reps)
        res[f"grconvnet_c8_forward_{name}_ms"] = min(ms, res.get(f"grconvnet_c8_forward_{name}_ms",
                                                                 ms))

    print(json.dumps(res, indent=1))
    c2f, fg = res["gadanext_c2f_ms_per_patch"], res["gadanext_full_grid_ms_per_patch"]
    print(f"GAdaNext coarse-to-fine: {c2f:.1f} ms/patch (target 20 ms: {c2f / 20:.2f}x of "
          f"budget; clearance 0: {res['gadanext_c2f_clearance0_ms_per_patch']:.1f} ms); full {res['gadanext_full_grid_candidates']}-candidate grid {fg:.1f} ms "
          f"(c2f is {fg / c2f:.2f}x faster); batched {res['gadanext_c2f_ms_per_patch_batched']:.2f}"
          f" ms/patch at batch {args.batch}")
    pc = res["gadanext_paper_c2f_ms_per_patch"]
    print(f"GAdaNext arch=paper (the whole network per candidate): {pc:.1f} ms/patch "
          f"coarse-to-fine, {pc / c2f:.1f}x the default head's")
    fb, fp = res["grconvnet_c8_forward_blocked_ms"], res["grconvnet_c8_forward_plain_ms"]
    print(f"GR-ConvNet C=8 forward, 9x9 layers on 2x2 blocks (default) {fb:.1f} ms vs plain "
          f"nn.Conv {fp:.1f} ms: {fp / fb:.2f}x faster")
    g8, g32 = res["grconvnet_c8_ms_per_image"], res["grconvnet_c32_ms_per_image"]
    print(f"GR-ConvNet 224x224: C=8 {g8:.1f} ms/image (target 50 ms: {g8 / 50:.2f}x of budget); "
          f"C=16 {res['grconvnet_c16_ms_per_image']:.1f} ms; C=32 {g32:.1f} ms ({g32 / g8:.2f}x "
          f"C=8)")


if __name__ == "__main__":
    main()
