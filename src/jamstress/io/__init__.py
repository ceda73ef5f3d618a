"""Bring your own packings: LAMMPS files in and out, experimental data (CSV/HDF5 schema, PeGS).

Schema and conventions: docs/experimental_schema.md.
"""

from .experiment import (read_experiment, read_experiment_csv, read_experiment_h5,
                         read_pegs, write_experiment_csv, write_experiment_h5)
from .lammps import (PAIR_COLUMN_NAMES, DumpFrame, LammpsData, iter_lammps_dump, lammps_input_snippet, mass_file_for,
                     read_dump_frames, read_lammps, read_lammps_data, read_spring_history, write_lammps_data,
                     write_spring_history)

__all__ = [
    "DumpFrame", "LammpsData", "PAIR_COLUMN_NAMES", "iter_lammps_dump",
    "lammps_input_snippet", "mass_file_for", "read_dump_frames", "read_experiment", "read_experiment_csv",
    "read_experiment_h5", "read_lammps", "read_lammps_data", "read_pegs", "read_spring_history", "write_experiment_csv",
    "write_experiment_h5", "write_lammps_data", "write_spring_history",
]
