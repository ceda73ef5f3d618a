"""LAMMPS files without LAMMPS: stored LAMMPS output (tests/data/lammps_small), writing, bad files."""

import json
from pathlib import Path

import numpy as np
import pytest

import jamstress as js
import jamstress.io as jio
from jamstress.stress import pressure as _pressure  # (1/2A) Σ F·r, DESIGN.md §2.5
from jamstress.io import commands

DATA = Path(__file__).parent / "data" / "lammps_small"
PAIR_COLS = "patom1 patom2 dist force fx fy fz p1 p2 p3"
MODEL = js.HertzMindlin(kn=2e5, gamma_n=40.0, mu=0.5, lever_arm="lammps")
DT = 5e-5


def _keyed(contacts):
    return {(int(a), int(b)): f for a, b, f in zip(contacts.i, contacts.j, contacts.force)}


def test_stored_lammps_step0_forces_and_pressure_are_recomputed():
    """LAMMPS 2025.7.22 output (make.py): imported pair/local forces = jamstress forces = LAMMPS per-atom forces."""
    p = jio.read_lammps(dump=DATA / "atoms.dump", pairs=DATA / "pairs.dump", frame=0, pair_columns=PAIR_COLS)
    assert p.n == 40 and p.metadata["timestep"] == 0 and p.periodic
    ref = json.loads((DATA / "pressure.json").read_text())["0"]
    assert abs(_pressure(p) - ref) <= 1e-10 * abs(ref)
    sim = js.Simulation(p, MODEL, DT, skin=0.1, check_dt=False)
    mine, theirs = _keyed(sim.contacts), _keyed(p.contacts)
    assert set(mine) == set(theirs) and len(mine) > 30
    scale = max(np.abs(f).max() for f in theirs.values())
    assert max(np.abs(mine[k] - theirs[k]).max() for k in mine) <= 1e-10 * scale
    atoms = next(jio.read_dump_frames(DATA / "atoms.dump")).sorted_by_id()
    f_ref = np.stack([atoms["fx"], atoms["fy"]], axis=1)
    assert np.abs(sim.forces - f_ref).max() <= 1e-10 * np.abs(f_ref).max()
    assert np.abs(sim.torques - atoms["tqz"]).max() <= 1e-10 * np.abs(atoms["tqz"]).max()
    assert abs(_pressure(sim.packing) - ref) <= 1e-10 * abs(ref)


def test_data_file_supplies_radii_and_disk_masses():
    d = jio.read_lammps(data=DATA / "in.data")
    p = jio.read_lammps(dump=DATA / "atoms.dump", frame=0)
    assert np.array_equal(d.ids, p.ids) and np.array_equal(d.radii, p.radii)
    # data density 1 with the disk convention = LAMMPS `set density/disc 1` (to an ulp)
    np.testing.assert_allclose(d.masses, p.masses, rtol=4e-16, atol=0)
    assert len(d.contacts) == 0


def test_frames_iterate_and_select_by_timestep():
    frames = list(jio.iter_lammps_dump(DATA / "atoms.dump", pairs=DATA / "pairs.dump", pair_columns=PAIR_COLS))
    assert [f.metadata["timestep"] for f in frames] == [0, 50]
    last = jio.read_lammps(dump=DATA / "atoms.dump", pairs=DATA / "pairs.dump", pair_columns=PAIR_COLS)
    by_ts = jio.read_lammps(dump=DATA / "atoms.dump", pairs=DATA / "pairs.dump", pair_columns=PAIR_COLS, timestep=50)
    assert np.array_equal(last.positions, frames[1].positions) and np.array_equal(by_ts.positions, last.positions)
    assert not np.array_equal(frames[0].positions, frames[1].positions)
    # after step 0 pair/local mixes velocities (DESIGN.md 2.2) but the virial pressure still follows from positions and
    # forces; the per-contact forces at step 50 differ from those applied only through the damping of ghost pairs
    ref = json.loads((DATA / "pressure.json").read_text())["50"]
    assert abs(_pressure(last) - ref) <= 1e-3 * abs(ref)


def test_pair_columns_from_colnames_and_aliases(tmp_path):
    text = (DATA / "pairs.dump").read_text().replace(
        "ITEM: ENTRIES c_pl[1] c_pl[2] c_pf[1] c_pf[2] c_pf[3] c_pf[4] c_pf[5] c_pf[6] c_pf[7] c_pf[8]",
        "ITEM: ENTRIES id1 id2 dist force fx fy fz fs1 fs2 fs3")
    (tmp_path / "pairs.dump").write_text(text)
    a = jio.read_lammps(dump=DATA / "atoms.dump", pairs=tmp_path / "pairs.dump", frame=0)
    b = jio.read_lammps(dump=DATA / "atoms.dump", pairs=DATA / "pairs.dump", frame=0, pair_columns=PAIR_COLS)
    assert np.array_equal(a.contacts.force, b.contacts.force)
    # the normal force may come from `force` alone (force·d/r) instead of fx fy
    c = jio.read_lammps(dump=DATA / "atoms.dump", pairs=DATA / "pairs.dump", frame=0,
                        pair_columns="patom1 patom2 dist force - - - p1 p2 -")
    np.testing.assert_allclose(c.contacts.force, b.contacts.force, rtol=0, atol=1e-12 * np.abs(b.contacts.force).max())


def test_round_trip_through_data_file_history_and_masses(tmp_path, dense):
    model = js.HertzMindlin(mu=0.5, gamma_n=50.0, lever_arm="lammps")
    sim = js.Simulation(dense.replace(masses=dense.masses * 1.1, inertia=None), model, 2e-5, check_dt=False)
    sim.run(200)
    p = sim.packing
    assert np.any(p.contacts.spring != 0)
    out = tmp_path / "p.data"
    jio.write_lammps_data(p, out, history_path=tmp_path / "p.hist.h5")
    assert jio.mass_file_for(out).exists()
    q = jio.read_lammps(data=out, masses=jio.mass_file_for(out), history=tmp_path / "p.hist.h5")
    assert np.array_equal(q.ids, p.ids + 1)  # LAMMPS ids start at 1
    for name in ("positions", "radii", "masses", "velocities", "omegas"):
        assert np.array_equal(getattr(q, name), getattr(p, name)), name
    assert q.box == p.box
    # springs come back from the history file: the two continue bit for bit
    a = js.Simulation(p, model, 2e-5, check_dt=False)
    b = js.Simulation(q.replace(ids=p.ids), model, 2e-5, check_dt=False)
    a.run(100)
    b.run(100)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.omegas, b.omegas)
    # without the history they diverge (the springs matter in this state)
    c = js.Simulation(q.replace(ids=p.ids, contacts=None), model, 2e-5, check_dt=False)
    c.run(100)
    assert not np.array_equal(a.velocities, c.velocities)


def test_input_snippet_names_the_model_and_files(dense):
    model = js.HertzMindlin(kn=1e5, mu=0.3, lever_arm="seed")
    text = jio.lammps_input_snippet(dense, model, 1e-4, data_file="x.data")
    assert "read_data x.data" in text and "variable jsmass atomfile x.data.mass" in text
    assert all(c in text for c in model.lammps_pair_commands()) and "fix 1 all nve/sphere disc" in text and "timestep 0.0001" in text
    assert "lever_arm='seed'" in text and "atom_modify map yes" in text
    assert text.index("atom_modify map yes") < text.index("read_data")


def test_cli_functions_import_and_export(tmp_path):
    out = commands.import_lammps(tmp_path / "p.h5", dump=DATA / "atoms.dump", pairs=DATA / "pairs.dump", frame=0,
                                 pair_columns=PAIR_COLS)
    p = js.Packing.load(out)
    assert len(p.contacts) > 30
    data = commands.export_lammps(out, tmp_path / "p.data", dt=5e-5, model=MODEL)
    assert data.exists() and (tmp_path / "p.data.mass").exists() and (tmp_path / "p.data.in").exists()
    q = jio.read_lammps(data=data, masses=jio.mass_file_for(data))
    assert np.array_equal(q.positions, p.positions) and np.array_equal(q.masses, p.masses)


# ------------------------------------------------------------------------------- malformed files


def _lines(name):
    return (DATA / name).read_text().splitlines(keepends=True)


def _atoms_header_line():
    return next(k for k, l in enumerate(_lines("atoms.dump")) if l.startswith("ITEM: ATOMS"))


def _bad_truncated(tmp):
    lines = _lines("atoms.dump")
    (tmp / "atoms.dump").write_text("".join(lines[:-5]))
    return dict(dump=tmp / "atoms.dump"), "atoms.dump:", "truncated"


def _bad_missing_column(tmp):
    lines = _lines("atoms.dump")
    out = []
    for l in lines:
        w = l.split()
        if l.startswith("ITEM: ATOMS"):
            out.append(l.replace(" x ", " "))
        elif len(w) == 11:
            out.append(" ".join(w[:2] + w[3:]) + "\n")
        else:
            out.append(l)
    (tmp / "atoms.dump").write_text("".join(out))
    return dict(dump=tmp / "atoms.dump", frame=0), f"atoms.dump:{_atoms_header_line() + 1}:", "missing position columns"


def _bad_column_count(tmp):
    lines = _lines("atoms.dump")
    k = _atoms_header_line() + 4
    lines[k] = " ".join(lines[k].split()[:-1]) + "\n"
    (tmp / "atoms.dump").write_text("".join(lines))
    return dict(dump=tmp / "atoms.dump", frame=0), f"atoms.dump:{k + 1}:", "expected 11 values"


def _bad_non_numeric(tmp):
    lines = _lines("atoms.dump")
    k = _atoms_header_line() + 7
    w = lines[k].split()
    w[2] = "0.5abc"
    lines[k] = " ".join(w) + "\n"
    (tmp / "atoms.dump").write_text("".join(lines))
    return dict(dump=tmp / "atoms.dump", frame=0), f"atoms.dump:{k + 1}:", "'0.5abc' is not a number"


def _bad_pair_id(tmp):
    lines = _lines("pairs.dump")
    k = next(i for i, l in enumerate(lines) if l.startswith("ITEM: ENTRIES")) + 3
    w = lines[k].split()
    w[1] = "999"
    lines[k] = " ".join(w) + "\n"
    (tmp / "pairs.dump").write_text("".join(lines))
    return (dict(dump=DATA / "atoms.dump", pairs=tmp / "pairs.dump", frame=0, pair_columns=PAIR_COLS),
            f"pairs.dump:{k + 1}:", "patom2 = 999: no atom with this id")


def _bad_data_ids(tmp):
    text = (DATA / "in.data").read_text().splitlines(keepends=True)
    k = next(i for i, l in enumerate(text) if l.startswith("Atoms")) + 2
    w = text[k].split()
    w[0] = "77"
    text[k] = " ".join(w) + "\n"
    v = next(i for i, l in enumerate(text) if l.startswith("Velocities")) + 2
    text[v] = "77 " + " ".join(text[v].split()[1:]) + "\n"
    (tmp / "in.data").write_text("".join(text))
    return dict(data=tmp / "in.data", dump=DATA / "atoms.dump", frame=0), "in.data:", "atom ids do not match"


def _bad_pairs_missing_tangential(tmp):
    return (dict(dump=DATA / "atoms.dump", pairs=DATA / "pairs.dump", frame=0,
                 pair_columns="patom1 patom2 dist force fx fy fz - - -"), "pairs.dump:", "missing pair column(s) p1, p2")


def _bad_pairs_unnamed(tmp):
    return dict(dump=DATA / "atoms.dump", pairs=DATA / "pairs.dump", frame=0), "pairs.dump:", "cannot tell what the columns"


def _bad_pairs_other_frame(tmp):
    lines = _lines("pairs.dump")
    # relabel the step-50 pairs frame as step 0 and drop the real one: dist no longer matches the atoms
    second = [i for i, l in enumerate(lines) if l.startswith("ITEM: TIMESTEP")][1]
    body = lines[second:]
    body[1] = "0\n"
    (tmp / "pairs.dump").write_text("".join(body))
    return (dict(dump=DATA / "atoms.dump", pairs=tmp / "pairs.dump", frame=0, pair_columns=PAIR_COLS), "pairs.dump:",
            "not from the same frame")


BAD = {f.__name__[5:]: f for f in (_bad_truncated, _bad_missing_column, _bad_column_count, _bad_non_numeric,
                                    _bad_pair_id, _bad_data_ids, _bad_pairs_missing_tangential, _bad_pairs_unnamed,
                                    _bad_pairs_other_frame)}


@pytest.mark.parametrize("case", list(BAD))
def test_malformed_lammps_files_give_one_line_errors_and_write_nothing(tmp_path, case):
    kwargs, where, why = BAD[case](tmp_path)
    out = tmp_path / "out.h5"
    with pytest.raises(js.JamstressError) as err:
        commands.import_lammps(out, **kwargs)
    msg = str(err.value)
    assert "\n" not in msg and where in msg and why in msg, msg
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".out.h5")]  # no temporary left behind
    # an existing output survives a failed import untouched
    out.write_bytes(b"keep")
    with pytest.raises(js.JamstressError):
        commands.import_lammps(out, **kwargs)
    assert out.read_bytes() == b"keep"


def test_truncated_last_frame_is_an_error_but_earlier_frames_read(tmp_path):
    lines = _lines("atoms.dump")
    (tmp_path / "a.dump").write_text("".join(lines[:-3]))
    assert jio.read_lammps(dump=tmp_path / "a.dump", frame=0).n == 40
    with pytest.raises(js.JamstressError, match=r"a\.dump:\d+: truncated: the frame at timestep 50 has 37 of 40 rows"):
        jio.read_lammps(dump=tmp_path / "a.dump")


def test_triclinic_and_wrong_atom_style_are_refused(tmp_path):
    text = (DATA / "atoms.dump").read_text().replace("ITEM: BOX BOUNDS pp pp pp", "ITEM: BOX BOUNDS xy xz yz pp pp pp")
    (tmp_path / "t.dump").write_text(text)
    with pytest.raises(js.JamstressError, match=r"t\.dump:5: triclinic"):
        jio.read_lammps(dump=tmp_path / "t.dump")
    (tmp_path / "d.data").write_text((DATA / "in.data").read_text().replace("Atoms # sphere", "Atoms # atomic"))
    with pytest.raises(js.JamstressError, match=r"d\.data:\d+: Atoms section is '# atomic'"):
        jio.read_lammps(data=tmp_path / "d.data")
