"""LAMMPS files out: a data file with its per-atom mass file, the spring history beside it, and an input snippet."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..._version import __version__
from ...errors import JamstressError
from ...model import HertzMindlin
from ...packing import Packing
from .._files import atomic_texts
from .history import write_spring_history

def _f(x) -> str:
    return repr(float(x))


def mass_file_for(path) -> Path:
    """Where :func:`write_lammps_data` puts the per-atom masses: ``<data>.mass`` beside the data file."""
    path = Path(path)
    return path.with_name(path.name + ".mass")


def write_lammps_data(packing: Packing, path, history_path=None, *, types=None, mass_path=None) -> Path:
    """Write ``packing`` as a LAMMPS data file (atom_style sphere, 2D) plus its per-atom mass file.

    Numbers are Python ``repr`` (shortest exact decimal), so LAMMPS reads the same doubles.
    Box ``[0, Lx] x [0, Ly] x [-0.5, 0.5]``; ``Atoms # sphere``: id type diameter density x y 0;
    ``Velocities``: id vx vy 0 0 0 ω. Ids are the packing ids (+1 for all if any id < 1, LAMMPS
    ids are positive). The density column is the 3D-equivalent m/(4/3 π r³), so a bare
    ``read_data`` gives the masses within an ulp; the mass file (``atomfile`` format,
    default ``<path>.mass``) restores them exactly with the commands of
    :func:`lammps_input_snippet`. ``types``: per-particle LAMMPS types (default all 1).
    The tangential springs are written to ``history_path`` (HDF5, :func:`write_spring_history`)
    when given; LAMMPS data files cannot hold them. All files appear together or not at all.
    Returns the data file path.
    """
    if not isinstance(packing, Packing):
        raise JamstressError(f"packing = {type(packing).__name__}: expected a jamstress.Packing")
    path = Path(path)
    mass_path = mass_file_for(path) if mass_path is None else Path(mass_path)
    n = packing.n
    typ = np.ones(n, np.int64) if types is None else np.asarray(types)
    if typ.shape != (n,) or not np.issubdtype(typ.dtype, np.integer) or typ.min() < 1:
        raise JamstressError(f"types = array of shape {typ.shape}: expected {n} positive integers")
    ids = packing.ids + (1 if packing.ids.min() < 1 else 0)
    r = packing.radii
    rho3 = packing.masses / (4.0 / 3.0 * math.pi * r ** 3)
    lx, ly = packing.box
    head = [f"LAMMPS data file written by jamstress {__version__}: {n} disks, atom_style sphere, 2D, "
            f"masses in {mass_path.name}, timestep = {int(packing.metadata.get('timestep', 0))}",
            "", f"{n} atoms", f"{int(typ.max())} atom types", "",
            f"0.0 {_f(lx)} xlo xhi", f"0.0 {_f(ly)} ylo yhi", "-0.5 0.5 zlo zhi", "", "Atoms # sphere", ""]
    pos, vel, om = packing.positions, packing.velocities, packing.omegas
    atoms = [f"{ids[k]} {typ[k]} {_f(2.0 * r[k])} {_f(rho3[k])} {_f(pos[k, 0])} {_f(pos[k, 1])} 0.0" for k in range(n)]
    vels = [f"{ids[k]} {_f(vel[k, 0])} {_f(vel[k, 1])} 0.0 0.0 0.0 {_f(om[k])}" for k in range(n)]
    masses = [f"# per-atom masses for 'variable NAME atomfile {mass_path.name}' (written by jamstress)", str(n)]
    masses += [f"{ids[k]} {_f(packing.masses[k])}" for k in range(n)]
    targets = [path, mass_path]
    with atomic_texts(*targets) as (fd, fm):
        fd.write("\n".join(head + atoms + ["", "Velocities", ""] + vels) + "\n")
        fm.write("\n".join(masses) + "\n")
        if history_path is not None:
            write_spring_history(packing.replace(ids=ids), history_path)
    return path


def lammps_input_snippet(packing: Packing, model: HertzMindlin, dt: float, *, data_file="packing.data",
                         mass_file=None, skin: float | None = None) -> str:
    """LAMMPS commands that continue ``packing`` (written by :func:`write_lammps_data`) with ``model``.

    The same set-up as the jamstress engine: units lj, 2D, ``atom_style sphere``, exact
    per-atom masses from the mass file, ``gran/hertz/history`` with the model's parameters,
    ``fix nve/sphere disc`` (convention "disk") and ``enforce2d``. Springs start at zero in
    LAMMPS (data files carry no history).
    """
    if not isinstance(model, HertzMindlin):
        raise JamstressError(f"model = {type(model).__name__}: expected a jamstress.HertzMindlin")
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise JamstressError(f"dt = {dt!r}: the time step must be a positive number")
    mass_file = str(mass_file_for(data_file)) if mass_file is None else mass_file
    skin = 0.3 * float(packing.radii.min()) if skin is None else float(skin)
    lines = ["# written by jamstress: continue this packing in LAMMPS (2D disks)",
             "units lj", "atom_style sphere", "dimension 2",
             "boundary p p p" if packing.periodic else "boundary f f p",
             "comm_modify vel yes", "atom_modify map yes  # needed by the atomfile variable",
             f"read_data {data_file}",
             f"variable jsmass atomfile {mass_file}", "set group all mass v_jsmass  # exact per-atom masses",
             f"neighbor {_f(skin)} bin", "neigh_modify delay 0 every 1 check yes",
             *model.lammps_pair_commands()]
    if packing.convention == "disk":
        lines.append("fix 1 all nve/sphere disc  # I = 1/2 m r^2")
    else:
        lines.append("fix 1 all nve/sphere  # I = 0.4 m r^2")
    lines += ["fix 2 all enforce2d", f"timestep {_f(dt)}", "compute jsp all pressure NULL virial"]
    notes = ["# the tangential spring history is not in the data file: LAMMPS starts all springs at zero"]
    if model.lever_arm != "lammps":
        notes.append(f"# note: the model uses lever_arm={model.lever_arm!r}; LAMMPS uses the radii (jamstress 'lammps')")
    factor = 0.5 if packing.convention == "disk" else 0.4
    if not np.allclose(packing.inertia, factor * packing.masses * packing.radii ** 2, rtol=1e-14, atol=0):
        notes.append("# note: this packing has custom moments of inertia; LAMMPS uses "
                     f"{factor} m r^2 from mass and radius")
    if not packing.periodic:
        notes.append("# note: walled frame; the frame walls are not represented (add fix wall/gran)")
    return "\n".join(lines + notes) + "\n"
