"""Regenerate this directory's small LAMMPS files (needs pip lammps mpich):

    .venv/bin/python tests/data/lammps_small/make.py

40 bidisperse disks (conftest.overlapping_packing, seed 5) with velocities and spins,
gran/hertz/history 2e5 NULL 40 NULL 0.5 1, dt 5e-5; frames at steps 0 and 50.
pressure.json holds LAMMPS' `compute pressure NULL virial` of each frame.
"""

import json
import sys
from pathlib import Path

here = Path(__file__).resolve().parent
sys.path.insert(0, str(here.parents[1]))
from conftest import overlapping_packing  # noqa: E402
import lammps_runner as lr  # noqa: E402

p = overlapping_packing(n=40, phi=0.86, seed=5, v_scale=1.5, w_scale=3.0)
lr.write_data_file(here / "in.data", p.box, p.positions, p.radii, p.velocities, p.omegas)
lmp = lr.open_lammps()
lmp.commands_list([
    "units lj", "atom_style sphere", "dimension 2", "boundary p p p", "comm_modify vel yes",
    f"read_data {here / 'in.data'}", "set type 1 density/disc 1.0", "neighbor 0.1 bin",
    "neigh_modify delay 0 every 1 check yes", "pair_style gran/hertz/history 200000.0 NULL 40.0 NULL 0.5 1",
    "pair_coeff * *", "fix 1 all nve/sphere disc", "fix 2 all enforce2d", "timestep 5e-05",
    "compute p all pressure NULL virial", "thermo_style custom step c_p", "thermo_modify norm no", "thermo 50",
    "compute pl all property/local patom1 patom2", "compute pf all pair/local dist force fx fy fz p1 p2 p3",
    f"dump a all custom 50 {here / 'atoms.dump'} vy id x tqz y radius fy vx omegaz fx mass",
    "dump_modify a format float %.17g",
    f"dump b all local 50 {here / 'pairs.dump'} c_pl[1] c_pl[2] c_pf[*]", "dump_modify b format float %.17g",
])
pressures = {}
lmp.command("run 0")
pressures[0] = lmp.last_thermo()["c_p"]
lmp.command("run 50 pre no post no")
pressures[50] = lmp.last_thermo()["c_p"]
lmp.close()
(here / "pressure.json").write_text(json.dumps({str(k): float(v) for k, v in pressures.items()}) + "\n")
