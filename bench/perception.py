"""Perception benchmark: rendering frames and computing their visual features.

Writes bench/results/perception.json with
- frames_per_s: top-down intersection frames drawn per second (`IntersectionRenderer`,
  with nuisance: texture, lighting, camera pose, sensor noise), at 96 and 224 pixels;
  median over 5 runs of 100 frames, one process;
- feature_ms_per_frame: EfficientNet-Lite0 features per frame (JAX, float32), for batches
  of 1 (the planner's per-step perception) and 64 (caching a dataset), at 96 pixels and
  resized to 224, and of the object-centric backbone (`_crop24`: the 24-pixel square
  around a vehicle, resized to 96); median of 5 runs after JIT warm-up;
- perception_step_ms: one planning step's perception of one opponent, frame to
  features (render + the object-centric backbone, batch 1, 96 px).

`--smoke` (tests/test_bench_smoke.py): 2 frames at 96 px, batch 1 at 96 px, one run each.

Usage: python bench/perception.py [--out DIR] [--smoke]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from inverse_games.perception import backbone, efficientnet_lite0
from inverse_games.rendering import Camera, IntersectionRenderer, NuisanceRange, sample_looks
from inverse_games.scenarios import Intersection

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from _bench import add_common_arguments, machine, start, write_json  # noqa: E402

REPEATS = 5


def _median_time(fn) -> float:
    times = []
    for _ in range(REPEATS):
        tic = time.perf_counter()
        fn()
        times.append(time.perf_counter() - tic)
    return float(np.median(times))


def frames_per_s(size: int, n: int = 100) -> float:
    scenario = Intersection()
    renderer = IntersectionRenderer(camera=Camera(size=size))
    rng = np.random.default_rng(0)
    state = np.asarray(scenario.approach_state())
    looks = sample_looks("colour", 0, rng=rng)[:2]
    nuisances = [NuisanceRange().sample(rng=rng) for _ in range(n)]

    def draw():
        for nuisance in nuisances:
            renderer.render_state(state, looks, nuisance)

    return n / _median_time(draw)


def feature_ms(batch: int, size: int, resize: int | None) -> float:
    backbone = efficientnet_lite0(resize=resize)
    run = jax.jit(jax.vmap(backbone))
    frames = jnp.asarray(
        np.random.default_rng(0).integers(0, 256, (batch, size, size, 3)), jnp.uint8
    )
    run(frames).block_until_ready()
    return 1e3 * _median_time(lambda: run(frames).block_until_ready()) / batch


def crop_feature_ms(batch: int) -> float:
    """The object-centric backbone (`efficientnet-lite0@96+crop24`): the 24-pixel square
    around a vehicle of a 96 px frame, resized to 96."""
    crop = backbone("efficientnet-lite0@96+crop24")
    run = jax.jit(jax.vmap(crop))
    frames = jnp.asarray(np.random.default_rng(0).integers(0, 256, (batch, 96, 96, 3)), jnp.uint8)
    centres = jnp.full((batch, 2), 40.0)
    run(frames, centres).block_until_ready()
    return 1e3 * _median_time(lambda: run(frames, centres).block_until_ready()) / batch


def main() -> None:
    global REPEATS
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_common_arguments(parser)
    args = parser.parse_args()
    start(args)
    sizes, n = ((96,), 2) if args.smoke else ((96, 224), 100)
    configs = ((1, 96, None), (64, 96, None), (1, 96, 224), (64, 96, 224))
    batches = (1, 64)
    if args.smoke:
        REPEATS, configs, batches = 1, configs[:1], (1,)
    results = {"machine": machine()}
    results["frames_per_s"] = {str(s): frames_per_s(s, n) for s in sizes}
    print("frames/s:", results["frames_per_s"])
    results["feature_ms_per_frame"] = {
        f"batch{b}_{s}px" + ("" if r is None else f"_resized{r}"): feature_ms(b, s, r)
        for b, s, r in configs
    }
    for b in batches:
        results["feature_ms_per_frame"][f"batch{b}_96px_crop24"] = crop_feature_ms(b)
    print("feature ms/frame:", results["feature_ms_per_frame"])
    results["perception_step_ms"] = (
        1e3 / results["frames_per_s"]["96"] + results["feature_ms_per_frame"]["batch1_96px_crop24"]
    )
    print(f"perception per step: {results['perception_step_ms']:.1f} ms")
    write_json(args.out / "perception.json", results)


if __name__ == "__main__":
    main()
