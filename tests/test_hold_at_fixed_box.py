"""benchmarks/hold_at_fixed_box.py: a jammed state held at its box keeps its pressure; an opened one sheds it."""

import pytest

import jamstress as js
from benchmark_scripts import load_benchmark


@pytest.fixture(scope="module")
def jammed():
    start = js.Packing.random(n=48, packing_fraction=0.55, seed=2)
    model = js.HertzMindlin()
    return js.compress(start, model, "frictional", strain_step=2e-3, target_pressure=2.0), model


def test_a_relaxed_jammed_state_keeps_its_pressure_and_stops_at_once(jammed):
    hold = load_benchmark("hold_at_fixed_box").hold
    result, model = jammed
    sim = js.Simulation(result.packing, model, result.settings.dt)
    rows = list(hold(sim, steps=10**6, chunk=10**4, force_tol=1e-7))
    assert len(rows) == 1 and rows[0]["converged"] and rows[0]["md_steps"] < 10**4
    assert rows[0]["pressure"] == pytest.approx(result.summary["pressure"], rel=1e-6)


def test_a_dilated_state_sheds_its_pressure(jammed):
    hold = load_benchmark("hold_at_fixed_box").hold
    result, model = jammed
    sim = js.Simulation(result.packing, model, result.settings.dt)
    sim.deform(1.02)  # every length 2 % longer: far below jamming again
    rows = list(hold(sim, steps=2 * 10**6, chunk=10**5, force_tol=1e-7))
    assert rows[-1]["converged"] and rows[-1]["pressure"] < 1e-3 * result.summary["pressure"]
