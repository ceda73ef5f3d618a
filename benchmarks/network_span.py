"""Does the contact network of a packing (or a run's checkpoint) span the periodic box?

The geometric contacts (centre distance < r_i + r_j), rattlers removed as ``Simulation.contact_summary`` removes
them (fewer than 2 contacts among the remaining disks, 3 at μ = 0, until none is left), then each cluster of the
rest walked breadth-first with unwrapped positions: a contact that closes a loop across the box gives the cluster
a winding (w_x, w_y) ≠ 0, and a cluster with one wraps the box. O(N²) memory: for the N ≤ a few thousand of the
fidelity cells (issue 30: is the dilute phase under global damping a box-spanning network before it jams?).

    python benchmarks/network_span.py runs/fidelity/<cell>/frictional/sample_000.ckpt.h5 [--min-contacts 2]
"""

from __future__ import annotations

import argparse
from collections import deque

import numpy as np


def spanning_clusters(positions, radii, box, min_contacts: int = 2) -> list:
    """The non-rattler clusters, largest first, each ``(members, windings)``: the disk indices (array) and the set
    of nonzero windings (w_x, w_y) of its loops across the box. positions (N, 2), radii (N,), box (L_x, L_y)."""
    x, r, box = np.asarray(positions, float), np.asarray(radii, float), np.asarray(box, float)
    d = x[:, None, :] - x[None, :, :]
    d -= box * np.round(d / box)  # minimum image: d[i, j] = x_i − x_j
    touch = np.linalg.norm(d, axis=-1) < r[:, None] + r[None, :]
    np.fill_diagonal(touch, False)
    alive = np.ones(len(r), bool)
    while (drop := alive & ((touch & alive).sum(axis=1) < min_contacts)).any():
        alive &= ~drop
    seen = np.zeros(len(r), bool)
    unwrapped = np.zeros_like(x)
    clusters = []
    for seed in np.flatnonzero(alive):
        if seen[seed]:
            continue
        seen[seed], unwrapped[seed] = True, x[seed]
        members, windings, queue = [seed], set(), deque([seed])
        while queue:
            i = queue.popleft()
            for j in np.flatnonzero(touch[i] & alive):
                there = unwrapped[i] - d[i, j]
                if not seen[j]:
                    seen[j], unwrapped[j] = True, there
                    members.append(j)
                    queue.append(j)
                elif (w := tuple(int(v) for v in np.round((unwrapped[j] - there) / box))) != (0, 0):
                    windings.add(w)
        clusters.append((np.array(members), windings))
    return sorted(clusters, key=lambda c: -len(c[0]))


def main(argv=None) -> int:
    from jamstress import h5

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("path", help="a packing file or a compress checkpoint (.ckpt.h5)")
    ap.add_argument("--min-contacts", type=int, default=2, help="rattler rule: 2 (frictional, the default) or 3 (μ 0)")
    a = ap.parse_args(argv)
    record = h5.load_checkpoint(a.path)["packing"] if a.path.endswith(".ckpt.h5") else h5.load_packing_record(a.path)
    clusters = spanning_clusters(record["positions"], record["radii"], record["box"], a.min_contacts)
    n = len(record["radii"])
    print(f"{a.path}: {n} disks, {sum(len(m) for m, _ in clusters)} non-rattlers in {len(clusters)} clusters")
    for members, windings in clusters[:5]:
        print(f"  {len(members)} disks, " + (f"wraps the box: windings {sorted(windings)}" if windings else "finite"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
