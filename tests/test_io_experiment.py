"""Experimental packings: CSV/HDF5 schema, PeGS .mat (synthetic, scipy.io.savemat), force balance, bad files."""

import math

import numpy as np
import pytest
from scipy.io import savemat

import jamstress as js
import jamstress.io as jio
from jamstress.io import commands

PX_PER_CM = 20.0
OFFSET_PX = 7.0  # the frame's upper-left corner in the image


def synthetic_experiment(seed=0, w=12.0, h=10.0):
    """A walled frame (cm, y up) of 1.0/1.4 cm disks with random, unbalanced contact forces (truth)."""
    rng = np.random.default_rng(seed)
    radii, pos = [], []
    y = 0.7
    row = 0
    while y + 0.7 <= h:
        x = 0.7 if row % 2 == 0 else 1.4
        while x + 0.7 <= w:
            r = 0.5 if rng.random() < 0.5 else 0.7
            px = min(max(x + rng.uniform(-0.05, 0.05), r), w - r)
            pos.append((px, y))
            radii.append(r)
            x += 1.45
        y += 1.3
        row += 1
    pos, radii = np.array(pos), np.array(radii)
    # the bottom row rests on the floor and the outermost disks touch the side walls exactly
    bottom = pos[:, 1] == 0.7
    pos[bottom, 1] = radii[bottom]
    left = np.isclose(pos[:, 0], radii) | (pos[:, 0] - radii < 0.06)
    pos[left, 0] = radii[left]
    n = len(radii)
    ids = rng.permutation(np.arange(100, 100 + n))
    i, j = [], []
    for a in range(n):
        for b in range(a + 1, n):
            if np.hypot(*(pos[a] - pos[b])) < radii[a] + radii[b] + 0.35:
                i.append(a), j.append(b)
    i, j = np.array(i), np.array(j)
    d = pos[i] - pos[j]
    u = d / np.linalg.norm(d, axis=1)[:, None]
    t = np.stack([-u[:, 1], u[:, 0]], axis=1)
    f = rng.uniform(0.2, 2.0, len(i))[:, None] * u + rng.uniform(-0.4, 0.4, len(i))[:, None] * t  # repulsive on i
    wi, wp, wf = [], [], []
    for a in np.nonzero(bottom)[0]:
        wi.append(a), wp.append((pos[a, 0], 0.0)), wf.append((rng.uniform(-0.3, 0.3), rng.uniform(0.5, 3.0)))
    for a in np.nonzero(pos[:, 0] == radii)[0]:
        wi.append(a), wp.append((0.0, pos[a, 1])), wf.append((rng.uniform(0.5, 3.0), rng.uniform(-0.3, 0.3)))
    return js.Packing(box=(w, h), positions=pos, radii=radii, ids=ids, periodic=False,
                      contacts=js.Contacts(i=i, j=j, force=f),
                      wall_contacts=js.WallContacts(i=np.array(wi), point=np.array(wp), force=np.array(wf)))


def to_image(p):
    """cm, y up → pixels, image axes (y down), frame corner at OFFSET_PX."""
    x = OFFSET_PX + PX_PER_CM * p[..., 0]
    y = OFFSET_PX + PX_PER_CM * (TRUTH_H - p[..., 1])
    return x, y


TRUTH_H = 10.0


def write_pegs_mat(packing, path, perturb=None):
    """A PeGS-like solved .mat: every contact on both particles, (forces, alphas, betas) in image axes."""
    n = packing.n
    xs, ys = to_image(packing.positions)
    per = [dict(neighbours=[], forces=[], alphas=[], betas=[]) for _ in range(n)]

    def add(a, other_id, point_img, force_phys):
        beta = math.atan2(point_img[1] - ys[a], point_img[0] - xs[a])
        fimg = np.array([force_phys[0], -force_phys[1]])
        theta = math.atan2(fimg[1], fimg[0])
        alpha = math.remainder(math.pi + beta - theta, 2 * math.pi)
        per[a]["neighbours"].append(other_id)
        per[a]["forces"].append(float(np.hypot(*fimg)))
        per[a]["alphas"].append(alpha)
        per[a]["betas"].append(beta)

    c = packing.contacts
    for m in range(len(c)):
        a, b = c.i[m], c.j[m]
        f = c.force[m] if perturb is None else c.force[m] * (1 + perturb * (m % 3 == 0))
        add(a, int(packing.ids[b]), (xs[b], ys[b]), c.force[m])
        add(b, int(packing.ids[a]), (xs[a], ys[a]), -f)
    w = packing.wall_contacts
    for m in range(len(w)):
        px, py = to_image(w.point[m])
        add(w.i[m], -1, (px, py), w.force[m])
    dtype = [(k, "O") for k in ("id", "x", "y", "r", "z", "forces", "alphas", "betas", "neighbours", "fitError")]
    arr = np.zeros((1, n), dtype=dtype)
    for k in range(n):
        arr[0, k] = (float(packing.ids[k]), xs[k], ys[k], PX_PER_CM * packing.radii[k], float(len(per[k]["forces"])),
                     np.array(per[k]["forces"]), np.array(per[k]["alphas"]), np.array(per[k]["betas"]),
                     np.array(per[k]["neighbours"], dtype=float), 1.0)
    savemat(path, {"particle": arr})


def pegs_frame(packing):
    return (OFFSET_PX, OFFSET_PX, OFFSET_PX + PX_PER_CM * packing.box[0], OFFSET_PX + PX_PER_CM * packing.box[1])


def assert_same_packing(a, b, rtol=1e-12):
    assert np.array_equal(a.ids, b.ids) and a.periodic is False and b.periodic is False
    np.testing.assert_allclose(a.box, b.box, rtol=rtol)
    np.testing.assert_allclose(a.positions, b.positions, rtol=rtol, atol=rtol * max(a.box))
    np.testing.assert_allclose(a.radii, b.radii, rtol=rtol)
    ka = {(int(a.ids[p]), int(a.ids[q])): f for p, q, f in zip(a.contacts.i, a.contacts.j, a.contacts.force)}
    kb = {(int(b.ids[p]), int(b.ids[q])): f for p, q, f in zip(b.contacts.i, b.contacts.j, b.contacts.force)}
    for (p, q), f in list(kb.items()):  # orientation may differ: force on the first id
        if (p, q) not in ka and (q, p) in ka:
            kb[(q, p)] = -kb.pop((p, q))
    assert set(ka) == set(kb)
    scale = max(np.abs(f).max() for f in ka.values())
    assert max(np.abs(ka[k] - kb[k]).max() for k in ka) <= rtol * scale
    wa = sorted(zip(a.ids[a.wall_contacts.i].tolist(), map(tuple, a.wall_contacts.point), map(tuple, a.wall_contacts.force)))
    wb = sorted(zip(b.ids[b.wall_contacts.i].tolist(), map(tuple, b.wall_contacts.point), map(tuple, b.wall_contacts.force)))
    assert [w[0] for w in wa] == [w[0] for w in wb] and len(wa) > 5
    np.testing.assert_allclose([w[1] for w in wa], [w[1] for w in wb], rtol=rtol, atol=rtol * max(a.box))
    np.testing.assert_allclose([w[2] for w in wa], [w[2] for w in wb], rtol=rtol, atol=rtol * scale)


@pytest.fixture
def truth():
    return synthetic_experiment()


def test_csv_and_pegs_mat_give_the_same_packing(tmp_path, truth):
    # truth is in cm with 1.0 cm small disks, so its units already are small diameters
    jio.write_experiment_csv(truth, tmp_path / "p.csv", tmp_path / "c.csv", length_unit="cm", force_unit="N")
    write_pegs_mat(truth, tmp_path / "solved.mat")
    from_csv = jio.read_experiment(tmp_path / "p.csv", tmp_path / "c.csv")
    from_mat = jio.read_pegs(tmp_path / "solved.mat", frame=pegs_frame(truth))
    assert_same_packing(from_csv, from_mat)
    assert_same_packing(from_csv, truth)
    assert from_mat.metadata["length_scale"] == 20.0 and from_mat.metadata["action_reaction_mismatch"] < 1e-14
    assert from_csv.box == truth.box and len(from_csv.contacts) > 50
    # the fx, fy form and the HDF5 form of the schema read back the same
    jio.write_experiment_csv(truth, tmp_path / "p2.csv", tmp_path / "c2.csv", forces="fx_fy", scale=2.5)
    assert_same_packing(jio.read_experiment(tmp_path / "p2.csv", tmp_path / "c2.csv"), truth)
    jio.write_experiment_h5(truth, tmp_path / "e.h5", length_unit="cm", scale=3.0)
    assert_same_packing(jio.read_experiment(tmp_path / "e.h5"), truth)


def test_pegs_image_axes_and_default_frame(tmp_path, truth):
    write_pegs_mat(truth, tmp_path / "solved.mat")
    p = jio.read_pegs(tmp_path / "solved.mat")  # frame = bounding box of the disks; origin at its lower-left corner
    lo = (truth.positions - truth.radii[:, None]).min(axis=0)
    np.testing.assert_allclose(p.positions, truth.positions - lo, atol=1e-12)
    # y down in the image: the floor contacts (bottom of the frame) push up
    floor = p.wall_contacts.force[p.wall_contacts.point[:, 1] < 1e-9]
    assert len(floor) > 3 and np.all(floor[:, 1] > 0)


def test_pegs_convention_single_contact(tmp_path):
    """β = 0 is the image's +x side; α = 0 is a purely normal (inward) force, α = +π/2 tangential (image down)."""
    def one(alpha, beta, f=2.0):
        arr = np.zeros((1, 1), dtype=[(k, "O") for k in ("x", "y", "r", "forces", "alphas", "betas", "neighbours")])
        arr[0, 0] = (50.0, 40.0, 10.0, np.array([f]), np.array([alpha]), np.array([beta]), np.array([-1.0]))
        savemat(tmp_path / "one.mat", {"particle": arr})
        return jio.read_pegs(tmp_path / "one.mat", frame=(0, 0, 100, 80)).wall_contacts

    w = one(0.0, 0.0)
    np.testing.assert_allclose(w.force[0], [-2.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(w.point[0], [3.0, 2.0])  # (50 + 10, 80 - 40) px / 20 px
    np.testing.assert_allclose(one(math.pi / 2, 0.0).force[0], [0.0, -2.0], atol=1e-15)
    np.testing.assert_allclose(one(0.0, math.pi / 2).force[0], [0.0, 2.0], atol=1e-15)  # image-down contact pushes up
    np.testing.assert_allclose(one(0.3, 1.1).force[0] @ [math.cos(-1.1), math.sin(-1.1)], -2.0 * math.cos(0.3))


def test_action_reaction_mismatch_is_averaged_and_reported(tmp_path, truth):
    write_pegs_mat(truth, tmp_path / "solved.mat", perturb=0.2)
    p = jio.read_pegs(tmp_path / "solved.mat", frame=pegs_frame(truth))
    assert abs(p.metadata["action_reaction_mismatch"] - 0.2 / 1.2) < 1e-12
    c = truth.contacts
    want = np.where((np.arange(len(c)) % 3 == 0)[:, None], 1.1 * c.force, c.force)
    got = {(int(p.ids[a]), int(p.ids[b])): f for a, b, f in zip(p.contacts.i, p.contacts.j, p.contacts.force)}
    for m in range(len(c)):
        a, b = int(truth.ids[c.i[m]]), int(truth.ids[c.j[m]])
        f = got[(a, b)] if (a, b) in got else -got[(b, a)]
        np.testing.assert_allclose(f, want[m], rtol=1e-12, atol=1e-12)


def _cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


def test_force_balance_reports_residuals(truth):
    fb = js.stress.force_balance(truth)
    # naive per-particle sums
    net = np.zeros((truth.n, 2))
    tq = np.zeros(truth.n)
    c, w = truth.contacts, truth.wall_contacts
    for m in range(len(c)):
        a, b, f = c.i[m], c.j[m], c.force[m]
        u = truth.positions[b] - truth.positions[a]
        u /= np.linalg.norm(u)
        net[a] += f
        net[b] -= f
        tq[a] += _cross(truth.radii[a] * u, f)
        tq[b] += _cross(-truth.radii[b] * u, -f)
    for m in range(len(w)):
        net[w.i[m]] += w.force[m]
        tq[w.i[m]] += _cross(w.point[m] - truth.positions[w.i[m]], w.force[m])
    np.testing.assert_allclose(fb.net_force, net, atol=1e-12)
    np.testing.assert_allclose(fb.net_torque, tq, atol=1e-12)
    s = fb.summary()
    touched = np.unique(np.concatenate([c.i, c.j, w.i]))
    assert s["particles_with_contacts"] == len(touched) > 40 and np.isnan(fb.relative[np.setdiff1d(np.arange(truth.n), touched)]).all()
    assert 0.05 < s["median_relative"] < 1.0  # random forces: unbalanced
    # a disk squeezed between two walls is balanced; a single tangential push has relative residual 1 and torque f r
    two = js.Packing(box=(2.0, 1.0), positions=[[0.5, 0.5]], radii=[0.5], periodic=False,
                     wall_contacts=js.WallContacts(i=[0, 0], point=[[0.0, 0.5], [1.0, 0.5]], force=[[3.0, 0.0], [-3.0, 0.0]]))
    b2 = js.stress.force_balance(two)
    assert np.all(b2.net_force == 0) and b2.relative[0] == 0 and b2.net_torque[0] == 0
    one = two.replace(wall_contacts=js.WallContacts(i=[0], point=[[0.0, 0.5]], force=[[0.0, 2.0]]))
    b1 = js.stress.force_balance(one)
    assert b1.relative[0] == 1.0 and b1.net_torque[0] == pytest.approx(-1.0)


def test_import_commands_record_force_balance(tmp_path, truth):
    write_pegs_mat(truth, tmp_path / "solved.mat")
    out = commands.import_pegs(tmp_path / "solved.mat", tmp_path / "p.h5", frame=pegs_frame(truth))
    p = js.Packing.load(out)
    assert not p.periodic and len(p.wall_contacts) == len(truth.wall_contacts)
    assert p.metadata["force_balance"] == js.stress.force_balance(p).summary()
    jio.write_experiment_csv(truth, tmp_path / "a.csv", tmp_path / "b.csv")
    q = js.Packing.load(commands.import_csv(tmp_path / "a.csv", tmp_path / "q.h5", contacts=tmp_path / "b.csv"))
    assert_same_packing(p, q)


def test_y_down_csv_flips_axes_and_tangential_sign(tmp_path, truth):
    jio.write_experiment_csv(truth, tmp_path / "p.csv", tmp_path / "c.csv")
    h = truth.box[1]
    lines = (tmp_path / "p.csv").read_text().splitlines()
    out = []
    for line in lines:
        if line.startswith("# y_axis"):
            out.append("# y_axis = down")
        elif line[0].isdigit():
            i, x, y, r = line.split(",")
            out.append(f"{i},{x},{h - float(y)!r},{r}")
        else:
            out.append(line)
    (tmp_path / "p.csv").write_text("\n".join(out) + "\n")
    cl = (tmp_path / "c.csv").read_text().splitlines()
    flipped = [cl[0]] + [",".join(w[:3] + [repr(-float(w[3])), w[4], repr(h - float(w[5]))])
                         for w in (line.split(",") for line in cl[1:])]
    (tmp_path / "c.csv").write_text("\n".join(flipped) + "\n")
    assert_same_packing(jio.read_experiment(tmp_path / "p.csv", tmp_path / "c.csv"), truth, rtol=1e-11)


# ------------------------------------------------------------------------------- malformed files


def _csv_case(tmp, truth, which, edit):
    jio.write_experiment_csv(truth, tmp / "p.csv", tmp / "c.csv")
    target = tmp / which
    lines = target.read_text().splitlines()
    k = edit(lines)
    target.write_text("\n".join(lines) + "\n")
    return lambda out: commands.import_csv(tmp / "p.csv", out, contacts=tmp / "c.csv"), f"{which}:{k}:"


def _mat_case(tmp, truth, mutate):
    write_pegs_mat(truth, tmp / "s.mat")
    from scipy.io import loadmat
    mat = loadmat(tmp / "s.mat")
    where = mutate(mat)
    savemat(tmp / "s.mat", {k: v for k, v in mat.items() if not k.startswith("__")})
    return lambda out: commands.import_pegs(tmp / "s.mat", out), where


def _set_row(lines, k, col, value):
    w = lines[k].split(",")
    w[col] = value
    lines[k] = ",".join(w)
    return k + 1


def _csv_header_row(lines):
    return next(k for k, line in enumerate(lines) if not line.startswith("#"))


MALFORMED = {
    "csv-non-numeric": (lambda t, p: _csv_case(t, p, "p.csv", lambda L: _set_row(L, _csv_header_row(L) + 3, 1, "1.2.3")),
                        "'1.2.3' is not a number"),
    "csv-missing-column": (lambda t, p: _csv_case(t, p, "p.csv", lambda L: (L.__setitem__(_csv_header_row(L), "id,x,r"),
                                                                            _csv_header_row(L) + 1)[1]),
                           "missing column(s) y"),
    "csv-wrong-count": (lambda t, p: _csv_case(t, p, "c.csv", lambda L: _set_row(L, 4, 2, "1,2")), "expected 6 values"),
    "csv-unknown-id": (lambda t, p: _csv_case(t, p, "c.csv", lambda L: _set_row(L, 2, 1, "5")), "id2 = 5: no particle"),
    "mat-no-struct": (lambda t, p: _mat_case(t, p, lambda m: (m.__setitem__("other", m.pop("particle")), "s.mat:")[1]),
                      "no variable 'particle'"),
    "mat-missing-field": (lambda t, p: _mat_case(t, p, lambda m: (m.__setitem__("particle", _drop_field(m["particle"], "r")),
                                                                  "s.mat:")[1]), "particle(1).r: missing field"),
    "mat-lengths": (lambda t, p: _mat_case(t, p, lambda m: (_trim(m["particle"], 2, "alphas"), "s.mat:")[1]),
                    "particle(3).alphas:"),
    "mat-unknown-neighbour": (lambda t, p: _mat_case(t, p, lambda m: (_set_nb(m["particle"], 4, 999.0), "s.mat:")[1]),
                              "= 999: no particle with this id"),
}


def _drop_field(arr, name):
    names = [n for n in arr.dtype.names if n != name]
    out = np.zeros(arr.shape, dtype=[(n, "O") for n in names])
    for n in names:
        out[n] = arr[n]
    return out


def _trim(arr, k, name):
    arr[name][0, k] = arr[name][0, k][:, :-1]


def _set_nb(arr, k, value):
    arr["neighbours"][0, k][0, 0] = value


@pytest.mark.parametrize("case", list(MALFORMED))
def test_malformed_experiment_files_give_one_line_errors_and_write_nothing(tmp_path, truth, case):
    make, why = MALFORMED[case]
    run, where = make(tmp_path, truth)
    out = tmp_path / "out.h5"
    with pytest.raises(js.JamstressError) as err:
        run(out)
    msg = str(err.value)
    assert "\n" not in msg and where in msg and why in msg, msg
    assert not out.exists()


def test_not_a_mat_file(tmp_path):
    (tmp_path / "x.mat").write_text("hello")
    with pytest.raises(js.JamstressError, match=r"x\.mat: not a readable MATLAB \.mat file"):
        jio.read_pegs(tmp_path / "x.mat")
