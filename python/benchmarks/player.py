"""Per-frame cost of the Python iterator, for `make bench` (bench/src/stages/embed.rs).

    python player.py PACKAGE SEED WARMUP FRAMES REPS

Each rep makes a new player (default options, SEED), plays WARMUP frames, then times FRAMES
frames; prints the best rep's seconds per frame as JSON: "raw" touches frame.raw_density and
frame.raw_attenuation (the quantized arrays), "f32" frame.density and frame.attenuation.
"""

import json
import sys
import time

import cloudloop


def play(pkg, seed, warm, frames, f32):
    player = iter(pkg.player(seed=seed))
    sink = 0
    for _ in range(warm):
        next(player)
    t0 = time.perf_counter()
    for _ in range(frames):
        f = next(player)
        if f32:
            d, a = f.density, f.attenuation
        else:
            d, a = f.raw_density, f.raw_attenuation
        sink += int(d[0, 0, 0]) + int(a[-1, -1, -1])
    return (time.perf_counter() - t0) / frames, sink


def main():
    path, seed, warm, frames, reps = sys.argv[1], *map(int, sys.argv[2:6])
    pkg = cloudloop.open(path)
    best = {"raw": float("inf"), "f32": float("inf")}
    for _ in range(reps):
        for mode in best:
            s, _ = play(pkg, seed, warm, frames, mode == "f32")
            best[mode] = min(best[mode], s)
    print(json.dumps(best))


if __name__ == "__main__":
    main()
