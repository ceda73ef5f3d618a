"""benchmarks/network_span.py: which contact clusters wrap the periodic box, on cases with a known answer and
against the engine's rattler count."""

import numpy as np
import pytest

import jamstress as js
from benchmark_scripts import load_benchmark


@pytest.fixture(scope="module")
def span():
    return load_benchmark("network_span")


def _row(n, box_x):
    """n disks of radius 0.5 in a row along x, one diameter minus 1e-3 apart, in a box (box_x, 10)."""
    return np.column_stack([np.arange(n) * 0.999 + 0.5, np.full(n, 5.0)]), np.full(n, 0.5), (box_x, 10.0)


def test_a_row_closed_across_the_box_wraps_it_and_an_open_one_is_all_rattlers(span):
    closed = span.spanning_clusters(*_row(10, 9.99))  # the last disk touches the first through the boundary
    assert len(closed) == 1 and len(closed[0][0]) == 10 and closed[0][1] == {(1, 0), (-1, 0)}
    assert span.spanning_clusters(*_row(10, 10.2)) == []  # the ends have one contact: removed one by one


def test_a_touching_triangle_is_a_finite_cluster(span):
    pos = np.array([[5.0, 5.0], [5.999, 5.0], [5.4995, 5.0 + 0.999 * np.sqrt(3) / 2]])
    (members, windings), = span.spanning_clusters(pos, np.full(3, 0.5), (20.0, 20.0))
    assert sorted(members) == [0, 1, 2] and windings == set()
    assert span.spanning_clusters(pos, np.full(3, 0.5), (20.0, 20.0), min_contacts=3) == []


def test_the_jammed_packings_non_rattlers_are_the_engines_and_span_the_box(span):
    res = js.compress(js.Packing.random(n=48, packing_fraction=0.55, seed=2), js.HertzMindlin(mu=0.5), "frictional",
                      strain_step=2e-3, target_pressure=2.0)
    p = res.packing
    clusters = span.spanning_clusters(p.positions, p.radii, p.box)
    non_rattlers = sum(len(members) for members, _ in clusters)
    assert non_rattlers == round(48 * (1 - p.metadata["compression"]["rattler_fraction"]))
    windings = clusters[0][1]
    assert any(wx for wx, _ in windings) and any(wy for _, wy in windings)  # a jammed network wraps both ways
