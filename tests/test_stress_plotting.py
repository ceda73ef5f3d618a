"""Force-chain maps and spectrum/variance figures."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import jamstress as js  # noqa: E402
from jamstress import plotting  # noqa: E402
from jamstress import stress as st  # noqa: E402


def chain_collection(ax, gid=plotting.FORCE_CHAIN_GID):
    found = [c for c in ax.collections if c.get_gid() == gid]
    assert len(found) == 1
    return found[0]


def cells_visited(a, b, box, n=20001):
    """Image cells (floor(x/L)) that the unwrapped segment a → b passes through, by fine sampling
    (an independent count of the periodic pieces; ignores pieces shorter than |b − a|/n)."""
    s = np.linspace(0, 1, n)[1:-1]
    pts = a[None, :] + s[:, None] * (b - a)[None, :]
    return {tuple(c) for c in np.floor(pts / np.asarray(box)).astype(int)}


def check_chains(packing, ax):
    """Drawn pieces lie in the box, one per image cell crossed, and add up to each bond's length."""
    lc = chain_collection(ax)
    segs = np.array(lc.get_segments())
    L = np.asarray(packing.box)
    g = st.contact_geometry(packing)
    fmag = np.hypot(*g.force.T)
    strong = np.nonzero(fmag >= fmag.mean())[0]
    if segs.size:
        assert np.all(segs >= 0.0) and np.all(segs <= L), "a drawn point lies outside the box"
    start = g.positions[g.i[strong]]
    end = start - g.r[strong]
    out = (end < 0) | (end > L)  # (bonds, axis): the bond crosses an x (y) edge of the box
    crossing = np.any(out, axis=1)
    three = np.all(out, axis=1).sum()  # bonds through a corner region: three pieces
    assert len(segs) == strong.size + crossing.sum() + three
    drawn = np.sum(np.hypot(*(segs[:, 1] - segs[:, 0]).T))
    assert drawn == pytest.approx(np.sum(g.length[strong]), rel=1e-12)
    return strong, crossing, segs, lc


def test_bond_across_one_edge_is_two_segments_and_through_a_corner_three():
    box = (10.0, 10.0)
    x = np.array([[9.8, 5.0], [0.4, 5.2],      # across x = L: two pieces
                  [9.9, 9.7], [0.3, 0.2],      # across both edges through the corner: three pieces
                  [4.0, 4.0], [4.9, 4.1],      # inside
                  [2.0, 7.0], [2.8, 7.1]])     # inside, weak
    c = js.Contacts(i=[0, 2, 4, 6], j=[1, 3, 5, 7], force=[[-3.0, 0.0], [-2.0, -2.0], [-2.5, 0.0], [-0.1, 0.0]])
    p = js.Packing(box=box, positions=x, radii=[0.45] * 8, contacts=c)
    ax = plotting.force_chains(p)
    strong, crossing, segs, lc = check_chains(p, ax)
    assert strong.tolist() == [0, 1, 2] and crossing.tolist() == [True, True, False]
    g = st.contact_geometry(p)
    assert [len(cells_visited(g.positions[a], g.positions[a] - r, box)) for a, r in zip(g.i[:3], g.r[:3])] == [2, 3, 1]
    assert len(segs) == 2 + 3 + 1
    # the first bond: x_0 → x_0 − r = (10.4, 5.2): pieces (9.8,5)→(10,5.0426) and (0,5.0426)→(0.4,5.2)
    ends = sorted(tuple(np.round(s, 6).ravel()) for s in segs)
    y_cut = 5.0 + 0.2 * (0.2 / 0.6)
    assert (0.0, round(y_cut, 6), 0.4, 5.2) in ends
    assert (9.8, 5.0, 10.0, round(y_cut, 6)) in ends
    # widths ∝ |F|, largest = max_width
    w = np.asarray(lc.get_linewidths())
    fm = np.array([3.0, 3.0, np.hypot(2, 2), np.hypot(2, 2), np.hypot(2, 2), 2.5])
    assert sorted(np.round(w / w.max(), 9)) == sorted(np.round(fm / fm.max(), 9))
    assert w.max() == pytest.approx(3.0)
    plt.close(ax.figure)


def test_threshold_options_and_errors():
    p = st.synthetic.random_contacts(200, 1.2, 3)
    g = st.contact_geometry(p)
    fm = np.hypot(*g.force.T)
    ax = plotting.force_chains(p, threshold="all", disks=False)
    assert len(chain_collection(ax).get_segments()) >= len(g)
    plt.close(ax.figure)
    ax = plotting.force_chains(p, threshold=float(np.quantile(fm, 0.9)))
    mask, _, t, _ = plotting.strong_contacts(p, float(np.quantile(fm, 0.9)))
    assert mask.sum() == np.sum(fm >= t) and 0 < mask.sum() < len(g) // 5
    plt.close(ax.figure)
    with pytest.raises(js.JamstressError, match="threshold"):
        plotting.force_chains(p, threshold="median")


def test_random_network_chains_stay_in_the_box():
    p = st.synthetic.random_contacts(400, 1.2, 7)
    ax = plotting.force_chains(p)
    strong, crossing, segs, _ = check_chains(p, ax)
    assert crossing.sum() > 5  # the test exercises boundary crossings
    disks = chain_collection(ax, plotting.DISK_GID)
    assert len(disks.get_offsets()) > p.n  # periodic images of disks cut by the edges
    plt.close(ax.figure)


def test_walled_frame_draws_frame_and_wall_contacts():
    x = np.array([[0.5, 3.0], [1.4, 3.0], [3.0, 0.5], [3.0, 1.4]])
    c = js.Contacts(i=[0, 2], j=[1, 3], force=[[-2.0, 0.0], [0.0, -1.0]])
    w = js.WallContacts(i=[0, 2], point=[[0.0, 3.0], [3.0, 0.0]], force=[[2.0, 0.0], [0.0, 0.2]])
    p = js.Packing(box=(6.0, 6.0), positions=x, radii=[0.5] * 4, periodic=False, contacts=c, wall_contacts=w)
    ax = plotting.force_chains(p, region=(1, 1, 5, 5))
    segs = np.array(chain_collection(ax).get_segments())
    assert len(segs) == 1  # mean |F| = 1.5: only the first contact, drawn unclipped
    np.testing.assert_allclose(segs[0], [[0.5, 3.0], [1.4, 3.0]])
    wl = np.array(chain_collection(ax, plotting.WALL_CONTACT_GID).get_segments())
    np.testing.assert_allclose(wl, [[[0.5, 3.0], [0.0, 3.0]]])  # the 0.2 wall force is below threshold
    rects = [a for a in ax.patches if isinstance(a, matplotlib.patches.Rectangle)]
    assert len(rects) == 2  # frame and analysis region
    assert ax.get_xlim()[0] < 0 < 6 < ax.get_xlim()[1]
    plt.close(ax.figure)


def test_spectrum_and_variance_plots_have_log_axes_units_and_guides(tmp_path):
    p = st.synthetic.random_contacts(400, 1.2, 1)
    s = st.pressure_spectrum(p, n_max=12, n_bins=6)
    ax = plotting.plot_pressure_spectrum(s)
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    assert "1/length" in ax.get_xlabel() and "force" in ax.get_ylabel()
    guide = [ln for ln in ax.get_lines() if ln.get_label() == r"$\propto k^{-1}$"]
    assert len(guide) == 1
    xg, yg = guide[0].get_data()
    slope = np.polyfit(np.log(xg), np.log(yg), 1)[0]
    assert slope == pytest.approx(-1.0, abs=1e-9)
    paths = plotting.save_figure(ax, tmp_path / "sp")
    assert [q.suffix for q in paths] == [".png", ".pdf"] and all(q.stat().st_size > 1000 for q in paths)
    assert paths[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    v = st.pressure_variance(p, [1.0, 2.0, 4.0])
    ax = plotting.plot_pressure_variance(v)
    slopes = sorted(np.polyfit(np.log(ln.get_data()[0]), np.log(ln.get_data()[1]), 1)[0]
                    for ln in ax.get_lines() if "propto" in str(ln.get_label()))
    np.testing.assert_allclose(slopes, [-2.0, -1.0], atol=1e-9)
    assert "length" in ax.get_xlabel() and "length" in ax.get_ylabel()
    plt.close(ax.figure)
    ax = plotting.plot_torque_spectrum(st.torque_spectrum(p, n_max=12, n_bins=6))
    assert ax.get_yscale() == "log" and "tau" in ax.get_ylabel()
    plt.close(ax.figure)


def test_a_title_wider_than_its_canvas_is_found_and_wrapped_onto_it(tmp_path):
    """texts_off_canvas sees a title cut at the canvas edge (the report's Fig. 2 once was); save_figure wraps it."""
    fig, axes = plt.subplots(1, 2, figsize=(6.4, 3.0))
    long = "Fig. 2: torque-density spectrum, frictional: S_τ → 0 as k → 0 (hyperuniform), " * 2
    axes[1].set_title(long, fontsize=9)
    fig.suptitle("A suptitle much wider than this small canvas, on purpose, so that it is cut at both edges", fontsize=14)
    fig.tight_layout()
    off = plotting.texts_off_canvas(fig)
    assert long in off and len(off) == 2
    plotting.fit_titles(fig)
    assert plotting.texts_off_canvas(fig) == []
    assert "\n" in axes[1].get_title() and axes[0].get_title() == ""
    plotting.save_figure(fig, tmp_path / "f", formats=("png",))
