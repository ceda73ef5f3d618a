"""Plain functions behind ``jamstress import …`` / ``jamstress export …`` (the typer app wires them).

Each reads everything first and writes its output atomically at the end, so a bad input file
leaves no output (and an existing output untouched). Each returns the path it wrote.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import JamstressError
from ..model import HertzMindlin
from ..stress import force_balance
from .experiment import read_experiment, read_pegs
from .lammps import lammps_input_snippet, read_lammps, write_lammps_data
from ._files import atomic_texts


def _save(packing, output, model=None) -> Path:
    output = Path(output)
    packing.save(output, model=model)
    return output


def import_lammps(output, *, data=None, dump=None, pairs=None, frame: int = -1, timestep: int | None = None,
                  history=None, pair_columns: str | None = None, convention: str = "disk", density: float | None = None,
                  masses=None, model: HertzMindlin | None = None) -> Path:
    """``jamstress import lammps [--data F] [--dump F] [--pairs F] [--frame K | --timestep T] -o packing.h5``."""
    p = read_lammps(data=data, dump=dump, pairs=pairs, frame=frame, timestep=timestep, history=history, model=model,
                    convention=convention, density=density, pair_columns=pair_columns, masses=masses)
    return _save(p, output, model=model)


def _with_balance(p):
    summary = force_balance(p).summary()
    return p.replace(metadata={**p.metadata, "force_balance": summary})


def import_pegs(mat_file, output, *, pixels_per_unit: float | None = None, frame=None, variable: str = "particle",
                alpha_sign: float = 1.0, force_unit: str = "N") -> Path:
    """``jamstress import pegs solved.mat -o packing.h5``; the force-balance summary goes into the metadata."""
    p = read_pegs(mat_file, variable=variable, pixels_per_unit=pixels_per_unit, frame=frame, alpha_sign=alpha_sign,
                  force_unit=force_unit)
    return _save(_with_balance(p), output)


def import_csv(particles, output, *, contacts=None, length_scale: float | None = None) -> Path:
    """``jamstress import csv particles.csv [contacts.csv] -o packing.h5`` (also an HDF5 experiment file)."""
    p = read_experiment(particles, contacts, length_scale=length_scale)
    return _save(_with_balance(p), output)


def export_lammps(packing_file, output, *, dt: float | None = None, history=None, input_file=None,
                  model: HertzMindlin | None = None) -> Path:
    """``jamstress export lammps packing.h5 -o packing.data [--dt DT]``.

    Writes the data file, its ``.mass`` file, the spring history (``history``, HDF5) when given,
    and, when ``dt`` is given, the LAMMPS input snippet (``input_file``, default
    ``<output>.in``) with the model stored in the packing file (or ``model``).
    """
    from ..h5 import load_model
    from ..model import HertzMindlin
    from ..packing import Packing

    packing = Packing.load(packing_file)
    output = Path(output)
    snippet = None
    if dt is not None:
        if model is None:
            stored = load_model(packing_file)
            model = None if stored is None else HertzMindlin.from_dict(stored)
        if model is None:
            raise JamstressError(f"{packing_file}: no model stored with the packing; pass one for the LAMMPS input snippet")
        snippet = lammps_input_snippet(packing, model, dt, data_file=output.name)
    write_lammps_data(packing, output, history_path=history)
    if snippet is not None:
        target = Path(input_file) if input_file is not None else output.with_name(output.name + ".in")
        with atomic_texts(target) as (fh,):
            fh.write(snippet)
    return output
