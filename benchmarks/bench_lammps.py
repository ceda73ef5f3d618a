"""LAMMPS anchor for jamstress benchmarks: gran/hertz/history on a dense 2D packing.

Run:  python benchmarks/bench_lammps.py [--n 16000] [--phi 0.84] [--steps 2000] [--mpi]

Prints particle-steps per second of LAMMPS (the anchor of DESIGN.md section 3)
for 1 and 2 OpenMP threads (and optionally 2 MPI ranks), with the contact
number.  Not a test.

OpenMP: ``-pk omp N`` plus ``pair_style gran/hertz/history/omp`` explicitly.
Never ``-sf omp``: it also swaps ``fix nve/sphere disc`` for an OpenMP fix that
integrates with sphere inertia 0.4 m r^2 (DESIGN.md 2.2).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))
import lammps_runner as lr  # noqa: E402

CACHE = HERE / ".cache"
R_SMALL, R_LARGE = 0.35, 0.49

# the benchmark's contact parameters (DESIGN.md: LAMMPS meanings)
DEFAULT_CONTACT = dict(kn=2.0e5, kt=None, gamma_n=5000.0, gamma_t=None, mu=0.5, dampflag=1, dt=2.0e-4)


def _f(x) -> str:
    return repr(float(x))


def _null(x) -> str:
    return "NULL" if x is None else _f(x)


def _pair_args(kn, kt, gamma_n, gamma_t, mu, dampflag) -> str:
    return f"{_f(kn)} {_null(kt)} {_f(gamma_n)} {_null(gamma_t)} {_f(mu)} {int(dampflag)}"


def _system_commands(data_file, *, skin, dt, density=1.0):
    return [
        "units lj",
        "atom_style sphere",
        "dimension 2",
        "boundary p p p",
        "comm_modify vel yes",
        f"read_data {data_file}",
        f"set group all density/disc {_f(density)}",
        f"neighbor {_f(skin)} bin",
        "neigh_modify delay 0 every 1 check yes",
        "fix 1 all nve/sphere disc",
        "fix 2 all enforce2d",
        f"timestep {_f(dt)}",
    ]


def _gather(lmp, name, ncol):
    ids = np.asarray(lmp.numpy.extract_atom("id"))
    nlocal = lmp.extract_global("nlocal")
    order = np.argsort(ids[:nlocal])
    arr = np.array(lmp.numpy.extract_atom(name), dtype=np.float64)[:nlocal][order]
    return arr[:, :ncol] if ncol else arr


def _max_overlap_ratio(box, pos, rad):
    """max over contacts of (R_i + R_j - r) / (R_i + R_j); 0 if none."""
    from scipy.spatial import cKDTree

    box = np.asarray(box, dtype=float)
    tree = cKDTree(np.mod(pos, box), boxsize=box)
    pairs = tree.query_pairs(2 * rad.max(), output_type="ndarray")
    if len(pairs) == 0:
        return 0.0
    d = pos[pairs[:, 0]] - pos[pairs[:, 1]]
    d -= np.round(d / box) * box
    rs = rad[pairs[:, 0]] + rad[pairs[:, 1]]
    return float(max(0.0, np.max((rs - np.hypot(d[:, 0], d[:, 1])) / rs)))


# ---------------------------------------------------------------------------
# dense packing
# ---------------------------------------------------------------------------


def make_dense_packing(n=16000, phi=0.84, seed=0, *, cache=True, verbose=False):
    """A jammed-like dense bidisperse packing, made by LAMMPS, cached as .npz.

    Radii 0.35/0.49, 50:50 (shuffled), square periodic box of packing fraction
    ``phi``.  Random positions, then energy minimisation (conjugate gradient)
    with the harmonic soft-disk potential ``pair_style harmonic/cut``
    (E = k (R_i + R_j - r)^2 for overlapping pairs) until the overlaps have
    relaxed.  Returns ``dict(box=(L, L), positions=(N, 2), radii=(N,))``.
    Cached under benchmarks/.cache/ (gitignored).
    """
    path = CACHE / f"dense_n{n}_phi{phi:.4f}_seed{seed}.npz"
    if cache and path.is_file():
        z = np.load(path)
        return dict(box=tuple(z["box"]), positions=z["positions"], radii=z["radii"])

    rng = np.random.default_rng(seed)
    radii = np.where(np.arange(n) < n // 2, R_SMALL, R_LARGE)
    rng.shuffle(radii)
    length = float(np.sqrt(np.pi * np.sum(radii**2) / phi))
    pos = rng.uniform(0.0, length, (n, 2))
    types = np.where(radii == R_SMALL, 1, 2)

    t0 = time.perf_counter()
    lmp = lr.open_lammps()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            data = os.path.join(tmp, "pack.data")
            lr.write_data_file(data, (length, length), pos, radii, types=types)
            lmp.commands_list(
                [
                    "units lj",
                    "atom_style sphere",
                    "dimension 2",
                    "boundary p p p",
                    f"read_data {data}",
                    "set group all density/disc 1.0",
                    "neighbor 0.3 bin",
                    "neigh_modify delay 0 every 1 check yes",
                    "pair_style harmonic/cut",
                    f"pair_coeff 1 1 1.0 {_f(2 * R_SMALL)}",
                    f"pair_coeff 1 2 1.0 {_f(R_SMALL + R_LARGE)}",
                    f"pair_coeff 2 2 1.0 {_f(2 * R_LARGE)}",
                    "fix 2 all enforce2d",
                    "thermo_style custom step pe fnorm",
                    "min_style cg",
                    "min_modify line quadratic",
                    "minimize 0.0 1.0e-6 3000 30000",
                ]
            )
        pe = lmp.get_thermo("pe")
        fnorm = lmp.get_thermo("fnorm")
        out_pos = _gather(lmp, "x", 2)
        out_rad = _gather(lmp, "radius", None)
    finally:
        lmp.close()
    if not np.array_equal(out_rad, radii):
        raise RuntimeError("radii were reordered")
    if verbose:
        print(f"make_dense_packing: N={n} phi={phi} L={length:.4f} "
              f"pe/N={pe:.3e} fnorm={fnorm:.3e} in {time.perf_counter() - t0:.1f} s")
    if cache:
        CACHE.mkdir(parents=True, exist_ok=True)
        (CACHE / ".gitignore").write_text("*\n")  # keep the cache out of git
        np.savez(path, box=np.array([length, length]), positions=out_pos, radii=radii)
    return dict(box=(length, length), positions=out_pos, radii=radii)


# ---------------------------------------------------------------------------
# timing
# ---------------------------------------------------------------------------


def lammps_steps_per_second(box, positions, radii, *, kn, kt, gamma_n, gamma_t, mu, dampflag,
                            dt, n_steps, skin, threads, warmup=100, return_info=False, velocities=None):
    """Particle-steps per second of LAMMPS gran/hertz/history, one MPI rank.

    ``threads=None``: the plain (non-OpenMP) pair style.  ``threads=k``:
    ``-pk omp k`` and ``pair_style gran/hertz/history/omp`` (never ``-sf omp``).
    Times ``run n_steps pre no post no`` after a warm-up ``run warmup``; the
    timed loop contains no setup.  With ``return_info=True`` returns
    ``(rate, info)`` with contacts per particle and max overlap / (R_i+R_j)
    at the end, and the thread count LAMMPS reports.  "contacts per
    particle" is the mean coordination number z = 2 N_contacts / N.
    ``velocities`` (N, 2): initial velocities (default: at rest).
    """
    n = len(radii)
    args = list(lr.QUIET_ARGS)
    style = "gran/hertz/history"
    if threads is not None:
        args += ["-pk", "omp", str(int(threads))]
        style += "/omp"
    lmp = lr.open_lammps(args)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            data = os.path.join(tmp, "bench.data")
            lr.write_data_file(data, box, positions, radii, velocities=velocities)
            lmp.commands_list(_system_commands(data, skin=skin, dt=dt))
        lmp.commands_list(
            [
                f"pair_style {style} {_pair_args(kn, kt, gamma_n, gamma_t, mu, dampflag)}",
                "pair_coeff * *",
                "compute c all contact/atom",
                "compute cs all reduce sum c_c",
                "compute p all pressure NULL virial",
                "thermo_style custom step ke c_cs c_p",
                "thermo_modify norm no",
                f"thermo {int(warmup + n_steps)}",
                f"run {int(warmup)}",
            ]
        )
        t0 = time.perf_counter()
        lmp.command(f"run {int(n_steps)} pre no post no")
        elapsed = time.perf_counter() - t0
        th = lmp.last_thermo()  # get_thermo() returns 0 for c_ keywords
        info = dict(
            threads_lammps=lmp.extract_setting("nthreads"),
            # compute contact/atom counts each contact once per partner: z = sum / N
            contacts_per_particle=th["c_cs"] / n,
            ke_per_particle=th["KinEng"] / n,
            pressure_virial=th["c_p"],
            elapsed_s=elapsed,
            max_overlap_ratio=_max_overlap_ratio(box, _gather(lmp, "x", 2), np.asarray(radii)),
        )
    finally:
        lmp.close()
    rate = n * n_steps / elapsed
    return (rate, info) if return_info else rate


_MPI_SCRIPT = """\
units lj
atom_style sphere
dimension 2
boundary p p p
comm_modify vel yes
read_data {data}
set group all density/disc 1.0
neighbor {skin} bin
neigh_modify delay 0 every 1 check yes
fix 1 all nve/sphere disc
fix 2 all enforce2d
timestep {dt}
pair_style gran/hertz/history {pair}
pair_coeff * *
thermo {thermo}
run {warmup}
run {n_steps} pre no post no
"""


def lammps_mpi_steps_per_second(box, positions, radii, *, kn, kt, gamma_n, gamma_t, mu, dampflag,
                                dt, n_steps, skin, ranks=2, warmup=100):
    """Same as :func:`lammps_steps_per_second` but ``ranks`` MPI ranks x 1 thread.

    Runs the wheel's ``lmp`` executable under the mpich wheel's ``mpiexec``
    (both in the venv) and reads LAMMPS' own "Loop time" of the timed run.
    """
    import lammps

    exe = Path(lammps.__file__).parent / "lmp"
    mpiexec = Path(sys.prefix) / "bin" / "mpiexec"
    if not exe.is_file() or not mpiexec.is_file():
        raise FileNotFoundError(f"need {exe} and {mpiexec}")
    env = dict(os.environ)
    env["LD_LIBRARY_PATH"] = os.pathsep.join(
        p for p in (str(Path(sys.prefix) / "lib"), env.get("LD_LIBRARY_PATH", "")) if p
    )
    env["OMP_NUM_THREADS"] = "1"
    with tempfile.TemporaryDirectory() as tmp:
        data = os.path.join(tmp, "bench.data")
        lr.write_data_file(data, box, positions, radii)
        script = os.path.join(tmp, "in.bench")
        Path(script).write_text(
            _MPI_SCRIPT.format(
                data=data, skin=_f(skin), dt=_f(dt), warmup=int(warmup), n_steps=int(n_steps),
                thermo=int(warmup + n_steps), pair=_pair_args(kn, kt, gamma_n, gamma_t, mu, dampflag),
            )
        )
        res = subprocess.run(
            [str(mpiexec), "-n", str(int(ranks)), str(exe), "-in", script, "-log", "none", "-nocite"],
            env=env, capture_output=True, text=True, cwd=tmp,
        )
    if res.returncode != 0:
        raise RuntimeError(f"mpiexec failed ({res.returncode}): {res.stderr[-2000:]}")
    loops = re.findall(r"Loop time of ([0-9.eE+-]+) on (\d+) procs for (\d+) steps", res.stdout)
    if not loops:
        raise RuntimeError("no 'Loop time' line in LAMMPS output:\n" + res.stdout[-2000:])
    elapsed, procs, steps = loops[-1]
    if int(procs) != ranks or int(steps) != n_steps:
        raise RuntimeError(f"unexpected run: {loops[-1]}")
    return len(radii) * n_steps / float(elapsed)


def check_stable(packing, n_steps=2000, **contact):
    """Run the packing under gran/hertz/history; return max overlap ratio and KE."""
    c = {**DEFAULT_CONTACT, **contact}
    rate, info = lammps_steps_per_second(
        packing["box"], packing["positions"], packing["radii"], n_steps=n_steps, skin=0.1,
        threads=None, return_info=True, **c,
    )
    return info


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=16000)
    ap.add_argument("--phi", type=float, default=0.84)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--skin", type=float, default=0.1)
    ap.add_argument("--threads", type=int, nargs="*", default=[1, 2])
    ap.add_argument("--mpi", action="store_true", help="also 2 MPI ranks x 1 thread")
    a = ap.parse_args(argv)

    pack = make_dense_packing(a.n, a.phi, a.seed, verbose=True)
    common = dict(DEFAULT_CONTACT, n_steps=a.steps, skin=a.skin)
    print(f"LAMMPS {a.n} disks phi={a.phi} kn={common['kn']:g} gamma_n={common['gamma_n']:g} "
          f"mu={common['mu']} dt={common['dt']:g} skin={a.skin} steps={a.steps}, {os.cpu_count()} cores")
    for th in [None, *a.threads]:
        rate, info = lammps_steps_per_second(pack["box"], pack["positions"], pack["radii"],
                                             threads=th, return_info=True, **common)
        label = "plain pair style, 1 thread" if th is None else f"/omp, {th} thread(s)"
        print(f"  {label:28s}: {rate:12.4g} particle-steps/s  "
              f"(contacts/particle {info['contacts_per_particle']:.3f}, "
              f"LAMMPS nthreads {info['threads_lammps']})")
    if a.mpi:
        rate = lammps_mpi_steps_per_second(pack["box"], pack["positions"], pack["radii"], ranks=2, **common)
        print(f"  {'2 MPI ranks x 1 thread':28s}: {rate:12.4g} particle-steps/s")


if __name__ == "__main__":
    main()
