"""LAMMPS files in and out: data files, ``dump custom`` atoms, ``dump local`` contacts.

Modules: ``dump`` (dump files), ``data`` (data and mass files), ``read`` (a Packing from them),
``history`` (the spring history file), ``write`` (data file, mass file, input snippet).

What is read (every requirement is checked; a violation is a one-line error naming the file
and line):

* **data file** (``read_data`` format, ``atom_style sphere``): header counts and box, the
  ``Atoms`` section ``id type diameter density x y z [ix iy iz]`` and optionally the
  ``Velocities`` section ``id vx vy vz wx wy wz``. Other sections are skipped.
* **atoms dump** (``dump custom``): any column order; ``id`` and a position pair (``x y``,
  ``xu yu``, ``xs ys`` or ``xsu ysu``) are required; ``radius`` (or ``diameter``) unless a data
  file gives the radii; optional ``mass``, ``vx vy``, ``omegaz``. Other columns (``fx fy tqz``,
  ``type``, …) are allowed and ignored by the packing; :func:`read_dump_frames` gives them.
* **pairs dump** (``dump local`` of ``compute property/local patom1 patom2`` and
  ``compute pair/local`` for a ``gran/*`` pair style). Needed columns: ``patom1 patom2``, the
  normal force ``fx fy`` (or ``force``), and the tangential force ``p1 p2``. LAMMPS facts
  (measured with LAMMPS 2025.7.22, ``gran/hertz/history``; see docs/experimental_schema.md):
  ``fx fy fz`` = ccel·(x₁ − x₂) is the *normal* force on patom1 only, ``force`` = ccel·r its
  signed magnitude, ``p1 p2 p3`` the tangential force on patom1, ``p4`` its magnitude,
  ``p5..p7`` the normal and ``p8..p10`` the tangential relative velocity (without the
  rotational part). The contact force on patom1 is (fx + p1, fy + p2). pair/local lists every
  pair of the neighbor list within the cutoff, touching or not (zeros); only touching pairs
  become contacts. Column names come from the header (``dump_modify colname``) or from
  ``pair_columns``.

Written: :func:`write_lammps_data` (data file + per-atom mass file for an ``atomfile``
variable, so masses survive bit for bit) and :func:`lammps_input_snippet`. LAMMPS data files do
not carry the tangential spring history; it goes to a separate small HDF5 file
(:func:`write_spring_history`), which jamstress (not LAMMPS) reads back.
"""

from .data import LammpsData, read_lammps_data
from .dump import PAIR_COLUMN_NAMES, DumpFrame, read_dump_frames
from .history import read_spring_history, write_spring_history
from .read import iter_lammps_dump, read_lammps
from .write import lammps_input_snippet, mass_file_for, write_lammps_data

__all__ = [
    "DumpFrame", "LammpsData", "read_dump_frames", "read_lammps_data", "read_lammps", "iter_lammps_dump",
    "write_lammps_data", "lammps_input_snippet", "write_spring_history", "read_spring_history",
    "PAIR_COLUMN_NAMES", "mass_file_for",
]
