"""The compression protocols with LAMMPS doing the MD on K MPI ranks (``compress(..., backend="lammps")``)."""
