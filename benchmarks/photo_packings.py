"""Packings relaxed at P = 72 for the photoelastic round trips (quick-preset protocol settings).

    python benchmarks/photo_packings.py N SEED OUT.h5

Frictional protocol, HertzMindlin defaults, start at φ = 0.5 and the quick preset's compress
settings (src/jamstress/reproduce.py): strain step 3e-4, |F|, |τ| < 1e-6, relaxations capped at
20000 steps, the final state relaxed up to 2e6 steps. tests/data/photo_packing_n64.h5 is
``python benchmarks/photo_packings.py 64 3 /tmp/n64.h5`` and photo_packing_n200.h5 is ``... 200 1 /tmp/n200.h5``,
both saved again with ``Packing.save`` (without the compression log). tests/data/photo_packing_n2000.h5
(the walled-frame bias, benchmarks/photo_walled_bias.py) is ``python benchmarks/photo_packings.py 2000 1
/tmp/n2000.h5`` at commit fcc824c (engine of that commit; 887 cycles, 7.9e6 MD steps, 1755 s on one
shared core: P = 71.99, φ = 0.8511, 3916 contacts, max |F| 1.0e-6), saved again the same way.
"""

import sys
import time

import jamstress
from jamstress.reproduce import PRESETS


def main(n: int, seed: int, out: str) -> None:
    start = jamstress.Packing.random(n, 0.5, seed)
    settings = dict(PRESETS["quick"]["compress"])
    t0 = time.perf_counter()
    result = jamstress.compress(start, jamstress.HertzMindlin(), "frictional", **settings)
    result.save(out)
    s = result.summary
    print(f"N = {n} seed {seed}: P = {s.get('pressure')}, phi = {result.packing.packing_fraction:.4f}, "
          f"{len(result.packing.contacts)} contacts, relaxed {s.get('relaxed')}, {time.perf_counter() - t0:.0f} s -> {out}")


if __name__ == "__main__":
    main(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3])
