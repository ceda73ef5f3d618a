"""Drive LAMMPS ``pair_style gran/hertz/history`` from Python, step by step.

Test and benchmark helper (the product's LAMMPS backend is ``jamstress.lammps_backend``).  We use
nothing but LAMMPS' public Python module (``pip install lammps mpich``); no
LAMMPS source is copied here.

LAMMPS facts this module relies on (checked against LAMMPS 2025.7.22, see
``tests/test_lammps_runner.py`` for the checks that can fail):

* ``run 0`` performs the setup: neighbor lists, one force evaluation at the
  given positions with the given (full-step) velocities.  During this setup
  call ``gran/hertz/history`` neither increments nor projects the tangential
  history (DESIGN.md 2.2).
* ``run K pre no post no`` after a first run skips the setup (the docs: "the
  old neighbor list is still valid as are the forces").  So forces are *not*
  recomputed at the start of the chunk, the history is carried over, and a
  sequence of such chunks is bitwise identical to one long run (tested, with
  friction and damping).  ``pre yes`` (the default) is NOT continuous: its
  setup force call re-evaluates the forces with full-step velocities and
  without history increment, which changes the damping and friction forces.
* Time-dependent fixes (``fix deform``) need ``run K start 0 stop N`` on
  every chunk; without it each ``pre no`` chunk restarts the ramp from its
  first step while keeping the initial box (measured: the box froze).
* ``change_box`` between ``pre no`` chunks gives wrong forces on the next step
  (measured: O(1) relative error at step 2); the run docs say a changed system
  needs the setup.  With ``pre yes`` it is valid but not continuous.
  ``fix deform ... remap x`` is the in-run way (see :func:`run_lammps`).
* 2D disk masses: ``read_data`` (atom_style sphere) assigns 4/3 pi r^3 rho even
  with ``dimension 2`` (measured); ``set type 1 density/disc rho`` resets them
  to pi r^2 rho (equal to np.pi*r*r*rho within 1 ulp, not bitwise).  The
  runner checks the masses LAMMPS ends up with.
* ``fix nve/sphere disc`` uses I = 1/2 m r^2.
* The pressure ``compute pressure NULL virial`` is only valid on a step on
  which the pair style tallied its virial; it is requested through
  ``thermo_style custom step c_p`` with ``thermo <every>`` so it is current on
  every frame, and read back with ``lmp.last_thermo()`` (the step is checked).
  ``lmp.get_thermo("c_p")`` is no substitute: it returns 0.0 for compute
  keywords (measured).
* The wheel's ``liblammps.so`` links ``libmpi.so.12`` from the ``mpich`` wheel,
  which lives in ``<venv>/lib`` and is not on the loader path unless
  ``LD_LIBRARY_PATH`` says so; ``import lammps`` succeeds but creating an
  instance fails.  :func:`open_lammps` (``jamstress.lammps_backend.library``)
  preloads that library with ``RTLD_GLOBAL`` first, so no ``LD_LIBRARY_PATH``
  is needed.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

import numpy as np

__all__ = [
    "LammpsUnavailable",
    "QUIET_ARGS",
    "lammps_available",
    "open_lammps",
    "write_data_file",
    "run_lammps",
]

from jamstress.lammps_backend.library import QUIET_ARGS, LammpsUnavailable, lammps_available, open_lammps  # noqa: E402


# loading: jamstress.lammps_backend.library finds libmpi.so.12 of the mpich wheel itself
# (no LD_LIBRARY_PATH); these names are re-exported for the tests and benchmarks.


# ----------------------------------------------------------------------------
# system set-up
# ----------------------------------------------------------------------------


def _f(x: float) -> str:
    """Exact decimal for a float (Python repr round-trips; LAMMPS uses strtod)."""
    return repr(float(x))


def write_data_file(path, box, positions, radii, velocities=None, omegas=None, *, density=1.0, types=None):
    """Write a LAMMPS data file (atom_style sphere, 2D, ids 1..N in input order).

    Numbers are written with ``repr`` so they round-trip exactly.  The density
    column is what ``read_data`` uses for a 3D sphere mass; the caller resets
    masses with ``set ... density/disc``.
    """
    pos = np.asarray(positions, dtype=np.float64)
    rad = np.asarray(radii, dtype=np.float64)
    n = len(rad)
    if pos.shape != (n, 2):
        raise ValueError(f"positions must have shape ({n}, 2), got {pos.shape}")
    vel = np.zeros((n, 2)) if velocities is None else np.asarray(velocities, dtype=np.float64)
    om = np.zeros(n) if omegas is None else np.asarray(omegas, dtype=np.float64)
    if vel.shape != (n, 2) or om.shape != (n,):
        raise ValueError("velocities must be (N, 2) and omegas (N,)")
    typ = np.ones(n, dtype=int) if types is None else np.asarray(types, dtype=int)
    ntypes = int(typ.max())
    lx, ly = (float(b) for b in np.broadcast_to(np.asarray(box, dtype=float), (2,)))
    lines = [
        "LAMMPS data file written by tests/lammps_runner.py",
        "",
        f"{n} atoms",
        f"{ntypes} atom types",
        "",
        f"0.0 {_f(lx)} xlo xhi",
        f"0.0 {_f(ly)} ylo yhi",
        "-0.5 0.5 zlo zhi",
        "",
        "Atoms # sphere",
        "",
    ]
    for i in range(n):
        lines.append(
            f"{i + 1} {typ[i]} {_f(2.0 * rad[i])} {_f(density)} {_f(pos[i, 0])} {_f(pos[i, 1])} 0.0"
        )
    lines += ["", "Velocities", ""]
    for i in range(n):
        lines.append(f"{i + 1} {_f(vel[i, 0])} {_f(vel[i, 1])} 0.0 0.0 0.0 {_f(om[i])}")
    Path(path).write_text("\n".join(lines) + "\n")


def _null(x) -> str:
    return "NULL" if x is None else _f(x)


def _sorted_by_id(lmp, name, ncol):
    ids = np.asarray(lmp.numpy.extract_atom("id"))
    nlocal = lmp.extract_global("nlocal")
    order = np.argsort(ids[:nlocal])
    arr = np.array(lmp.numpy.extract_atom(name), dtype=np.float64, copy=True)[:nlocal]
    arr = arr[order]
    if ncol is None:
        return arr
    return arr[:, :ncol] if arr.ndim == 2 else arr


def _box(lmp):
    boxlo, boxhi, *_ = lmp.extract_box()
    return np.array(boxlo[:2]), np.array(boxhi[:2])


def run_lammps(
    box,
    positions,
    radii,
    velocities=None,
    omegas=None,
    *,
    kn=None,
    kt=None,
    gamma_n=None,
    gamma_t=None,
    mu=None,
    dampflag=1,
    pair_commands=None,
    dt,
    n_steps,
    every=1,
    skin=0.1,
    density=1.0,
    compress_factor=None,
    compress_about="center",
    compress_method="deform",
    deform_scale=None,
    continuous=True,
    cmdargs=None,
    boundary="p p p",
    extra_commands=(),
):
    """Run LAMMPS ``gran/hertz/history`` on a 2D periodic disk system.

    Set-up: ``units lj``, ``atom_style sphere``, ``dimension 2``,
    ``boundary p p p``, box [0, Lx] x [0, Ly] x [-0.5, 0.5], atoms from a data
    file with ids 1..N in input order, ``set type 1 density/disc density``
    (masses density*pi*r^2, verified), ``comm_modify vel yes``,
    ``neighbor skin bin``, ``neigh_modify delay 0 every 1 check yes``,
    ``pair_style gran/hertz/history kn kt gamma_n gamma_t mu dampflag``
    (None -> NULL) or the given ``pair_commands`` (pair_style and pair_coeff, e.g. a
    ``HertzMindlin.lammps_pair_commands()``), ``fix nve/sphere disc``, ``fix enforce2d``, ``timestep dt``.
    Then ``run 0`` (frame 0) and ``run every start 0 stop n_steps pre no post
    no`` chunks (frames every ``every`` steps up to ``n_steps``, which must be
    a multiple of ``every``); the chunks are bitwise one continuous run
    (tested).  With ``continuous=False`` the chunks use ``pre yes``: only to
    demonstrate that that is a different trajectory.

    Frame contents at step s: positions (wrapped into the box by LAMMPS),
    velocities and omegas after the full step s; forces and torques from the
    force evaluation of step s (computed at the step-s positions with the
    half-step velocities, as Verlet does; at s = 0 the setup evaluation with
    the initial velocities and zero history).

    Compression (``compress_factor=f``, optional; f < 1 compresses):
    both box lengths are multiplied by f once per step.

    ``compress_method="deform"`` (the one to compare against):
    ``fix deform 1 x trate R y trate R remap x`` with R = ln(f)/dt, so
    L(s) = L0 exp(R s dt) = L0 f^s.  LAMMPS applies it at the END of each step
    (end_of_step, after the second half kick): the forces and torques of frame
    s were computed before the rescale, the positions of frame s are after it,
    velocities are not changed, and the next step's first half kick uses the
    pre-rescale forces (no force re-evaluation).  The box is scaled about its
    MID POINT (LAMMPS docs; box_lo moves), i.e. x' - lo' = f (x - lo): the
    origin-scaled trajectory that jamstress computes (box lo = 0) is
    ``positions - box_lo[:, None, :]`` (up to rounding, checked to 1e-13).
    Chunks stay one continuous run because every ``run`` carries
    ``start 0 stop n_steps`` (otherwise fix deform restarts its ramp per
    chunk).  The pressure of frame s is evaluated by thermo AFTER the rescale:
    W_s / (2 A_s') with the virial W_s of the step-s forces and the
    post-rescale area A_s' = f^2 A_s.

    ``boundary`` is LAMMPS' boundary command's argument; ``extra_commands`` come after the pair style (walls:
    ``HertzMindlin.lammps_wall_commands`` under ``boundary="f f p"``).

    Pure shear (``deform_scale=(Sx, Sy)``, optional, instead of compression): ``fix deform 1 x scale Sx
    y scale Sy remap x`` over the whole run (``start 0 stop n_steps``): L(s) = L0 (1 + (S − 1) s/n_steps),
    applied at the end of each step and about the box centre, as the compression above.

    ``compress_method="change_box"`` (for demonstration only):
    ``change_box`` between one-step runs, about the origin
    (``x final 0 fLx y final 0 fLy remap``) or about the centre
    (``x scale f y scale f remap``), per ``compress_about``.  This needs a full
    setup (pre yes) after each change_box: with ``pre no`` the forces of the
    next step are wrong (measured; the run docs say changing the system
    requires the setup).  With pre yes the forces are recomputed after the
    rescale and the history is not incremented on that evaluation, so it is
    NOT the same dynamics as fix deform even without damping.
    ``box_lo``/``box_hi`` per frame are returned so callers can unwrap.

    Returns a dict of numpy arrays: ``step`` (n_frames,), ``positions``,
    ``velocities``, ``forces`` (n_frames, N, 2), ``omegas``, ``torques``
    (n_frames, N), ``pressure_virial`` (n_frames,), ``box_lo``, ``box_hi``
    (n_frames, 2), ``masses`` (N,), ``radii`` (N,) as LAMMPS holds them.
    """
    if n_steps % every:
        raise ValueError("n_steps must be a multiple of every")
    pos = np.asarray(positions, dtype=np.float64)
    rad = np.asarray(radii, dtype=np.float64)
    n = len(rad)
    lx, ly = (float(b) for b in np.broadcast_to(np.asarray(box, dtype=float), (2,)))

    lmp = open_lammps(cmdargs)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            data = os.path.join(tmp, "in.data")
            write_data_file(data, (lx, ly), pos, rad, velocities, omegas, density=density)
            lmp.commands_list(
                [
                    "units lj",
                    "atom_style sphere",
                    "dimension 2",
                    f"boundary {boundary}",
                    "comm_modify vel yes",
                    f"read_data {data}",
                ]
            )
        lmp.commands_list(
            [
                f"set type 1 density/disc {_f(density)}",
                f"neighbor {_f(skin)} bin",
                "neigh_modify delay 0 every 1 check yes",
                *(pair_commands or [f"pair_style gran/hertz/history {_f(kn)} {_null(kt)} {_f(gamma_n)} "
                                    f"{_null(gamma_t)} {_f(mu)} {int(dampflag)}", "pair_coeff * *"]),
                *extra_commands,
                "fix 1 all nve/sphere disc",
                "fix 2 all enforce2d",
                f"timestep {_f(dt)}",
                "compute p all pressure NULL virial",
                "thermo_style custom step c_p",
                "thermo_modify norm no",
                f"thermo {1 if compress_factor is not None else int(every)}",
            ]
        )
        if lmp.get_natoms() != n:
            raise RuntimeError(f"LAMMPS has {lmp.get_natoms()} atoms, expected {n}")
        masses = _sorted_by_id(lmp, "rmass", None)
        lrad = _sorted_by_id(lmp, "radius", None)
        if not np.array_equal(lrad, rad):
            raise RuntimeError("LAMMPS radii differ from the input radii")
        if not np.allclose(masses, np.pi * rad * rad * density, rtol=1e-15, atol=0):
            raise RuntimeError("LAMMPS masses are not density*pi*r^2")

        frames = {k: [] for k in ("step", "positions", "velocities", "omegas", "forces",
                                  "torques", "pressure_virial", "box_lo", "box_hi")}

        def record():
            step = lmp.extract_global("ntimestep")
            th = lmp.last_thermo()
            if th is None or int(th["Step"]) != step:
                raise RuntimeError(f"thermo (pressure) not current at step {step}")
            lo, hi = _box(lmp)
            frames["step"].append(step)
            frames["positions"].append(_sorted_by_id(lmp, "x", 2))
            frames["velocities"].append(_sorted_by_id(lmp, "v", 2))
            frames["omegas"].append(_sorted_by_id(lmp, "omega", None)[:, 2])
            frames["forces"].append(_sorted_by_id(lmp, "f", 2))
            frames["torques"].append(_sorted_by_id(lmp, "torque", None)[:, 2])
            frames["pressure_virial"].append(float(th["c_p"]))
            frames["box_lo"].append(lo)
            frames["box_hi"].append(hi)

        if deform_scale is not None:
            sx, sy = (float(x) for x in deform_scale)
            lmp.command(f"fix 3 all deform 1 x scale {_f(sx)} y scale {_f(sy)} remap x")
        if compress_factor is not None:
            if compress_method == "deform":
                if compress_about != "center":
                    raise ValueError(
                        "fix deform scales about the box centre: pass compress_about='center' "
                        "and use positions - box_lo for origin scaling"
                    )
                rate = math.log(float(compress_factor)) / float(dt)
                lmp.command(f"fix 3 all deform 1 x trate {_f(rate)} y trate {_f(rate)} remap x")
            elif compress_method == "change_box":
                continuous = False  # pre no after change_box gives wrong forces
            else:
                raise ValueError("compress_method must be 'deform' or 'change_box'")
        # start/stop make every chunk part of one run as far as time-dependent
        # fixes (fix deform) are concerned; without them fix deform restarts
        # its ramp at each chunk while keeping its initial box (measured).
        span = f"start 0 stop {int(n_steps)}"
        lmp.command(f"run 0 {span}")
        record()
        chunk = f"{span} pre no post no" if continuous else span
        if compress_factor is None or compress_method == "deform":
            for _ in range(n_steps // every):
                lmp.command(f"run {int(every)} {chunk}")
                record()
        else:
            f = float(compress_factor)
            if compress_about not in ("origin", "center"):
                raise ValueError("compress_about must be 'origin' or 'center'")
            for s in range(1, n_steps + 1):
                lmp.command(f"run 1 {chunk}")
                if compress_about == "origin":
                    lo, hi = _box(lmp)
                    # lo is 0 throughout in this mode
                    lmp.command(
                        f"change_box all x final 0.0 {_f(f * (hi[0] - lo[0]))} "
                        f"y final 0.0 {_f(f * (hi[1] - lo[1]))} remap units box"
                    )
                else:
                    lmp.command(f"change_box all x scale {_f(f)} y scale {_f(f)} remap")
                if s % every == 0:
                    record()
        out = {k: np.asarray(v) for k, v in frames.items()}
        out["masses"] = masses
        out["radii"] = lrad
        return out
    finally:
        lmp.close()
