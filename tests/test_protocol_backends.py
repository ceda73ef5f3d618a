"""The protocol suite (tests/protocol_suite.py) on every registered backend, skipping where a capability is missing.

numba runs here; cuda on numba's CUDA simulator (the subprocess of tests/cuda_scenarios.py, see
conftest.py); lammps here, one rank, where LAMMPS is installed (marker ``lammps``); a backend
registered later runs here when its module imports. Every backend must give the numba backend's
results: the same bits, except the cuda log's pressure and kinetic energy (tree sums on the device:
last-bit differences allowed there and in the summary's pressure, the last row's), and LAMMPS: the
same cycles, MD steps, convergence, jamming and settling tries, every other number within LAMMPS_RTOL
(measured: 3e-9 before the first hand-over; 4e-4 after the friction switch, where LAMMPS' new pair style
needs a setup, and the capped relaxations amplify it), but the sliding fraction, LAMMPS' own count of
contacts within 1e-9 of the Coulomb bound (one contact more or fewer, measured).
"""

import functools

import numpy as np
import pytest

import protocol_suite as suite
from jamstress import backends

# the scenarios cap their relaxations on purpose (they compare backends, not balance): the protocol warns
pytestmark = pytest.mark.filterwarnings("ignore:.*final state not relaxed:RuntimeWarning")
LAMMPS_RTOL = 1e-3


def _lammps_here() -> bool:
    from jamstress.lammps_backend.library import lammps_available

    return lammps_available()


@functools.lru_cache(maxsize=None)
def _in_process(name: str, backend: str) -> dict:
    return suite.SCENARIOS[name][0](backend)


def _results(name: str, backend: str, simulated) -> dict:
    fn, needs = suite.SCENARIOS[name]
    missing = needs - backends.get(backend).capabilities
    if missing:
        pytest.skip(f"the {backend} backend lacks {', '.join(sorted(missing))}")
    if backend == "lammps" and not _lammps_here():
        pytest.skip("LAMMPS (pip install lammps mpich) is not available")
    if backend == "cuda":
        return simulated[f"suite_{name}"]
    if backend != "numba":
        try:
            backends.load(backend)
        except ImportError as exc:
            pytest.skip(f"the {backend} backend does not import here: {exc}")
    return _in_process(name, backend)


@pytest.fixture(params=[pytest.param(name, marks=pytest.mark.lammps) if name == "lammps" else name
                        for name in backends.names()])
def backend(request):
    return request.param


def test_first_cycle_overshoot_settles_from_an_unstressed_start(backend, simulated):
    """One cycle passes the target; settling (bracket −strain_step at P = 0) lands in the band, or keeps the
    relaxed overshoot: never below the band, and the cycle count stays 1."""
    r = _results("first_cycle_overshoot", backend, simulated)
    target, tol = 0.05, 0.2
    assert int(r["cycles"]) == 1 and int(r["settle_iterations"]) >= 1
    assert r["log_pressure"][0] > (1 + tol) * target  # the overshoot of cycle 1
    assert float(r["pressure"]) >= (1 - tol) * target
    assert bool(r["on_target"]) or float(r["pressure"]) == r["log_pressure"][0]
    assert np.all(r["log_cycle"] == 1) and r["log_cycle"].size == 1 + int(r["settle_iterations"]) + (
        0 if bool(r["on_target"]) else 1)


def test_stopped_and_resumed_equals_one_run(backend, simulated):
    r = _results("stop_and_resume", backend, simulated)
    names = [k[len("whole_"):] for k in r if k.startswith("whole_")]
    assert len(names) > 5
    for name in names:
        assert np.array_equal(r[f"whole_{name}"], r[f"resumed_{name}"]), name


def test_capped_cycles_relax_the_final_state_and_jam_as_configured(backend, simulated):
    """Finite-rate compression (protocols.Compressor.run): an unconverged overshoot relaxes on with the final
    cap, in a row of its own (same cycle, no strain step); one that falls below the band compresses on;
    the settling tries use the final cap; jamming is read on capped states only with a rigid backbone."""
    r = _results("capped_relaxations", backend, simulated)
    for name, (_, _, s) in suite.CAPPED_RUNS.items():
        cycle, steps = r[f"{name}_log_cycle"], r[f"{name}_log_md_steps"]
        pressure, converged = r[f"{name}_log_pressure"], r[f"{name}_log_converged"].astype(bool)
        rattlers, jammed = r[f"{name}_log_rattler_fraction"], r[f"{name}_log_jammed"].astype(bool)
        tries = int(r[f"{name}_settle_iterations"])
        compressing = len(cycle) - tries  # the rows before settling: cycles and final relaxations
        final = np.zeros(len(cycle), bool)
        final[1:compressing] = cycle[1:compressing] == cycle[:compressing - 1]
        cycles = ~final & (np.arange(len(cycle)) < compressing)
        assert np.all(steps[cycles] <= s["max_relax_steps"] + 1) and np.all(steps[final] <= s["final_relax_steps"])
        assert np.all(pressure[np.nonzero(final)[0] - 1] >= s["target_pressure"])  # each follows an overshoot
        assert not np.any(converged[np.nonzero(final)[0] - 1])  # ... that did not converge in its cap
        fell_short = final[:compressing - 1] & cycles[1:compressing]
        assert fell_short.sum() >= 2 and np.all(pressure[:compressing - 1][fell_short] < 0.95 * s["target_pressure"])
        assert 1 <= tries < 20 and bool(r[f"{name}_on_target"]) and np.all(steps[compressing:] <= s["final_relax_steps"] + 1)
        assert steps[compressing:].max() == s["final_relax_steps"] + 1  # a try that used the whole final cap
        first = int(np.argmax(jammed))
        assert jammed[first] and np.all(jammed[first:]) and pressure[first] > 1e-4
        if name == "backbone":  # jammed on a capped cycle with a backbone; no earlier state qualified
            assert cycles[first] and not converged[first] and rattlers[first] < 0.5
            assert not np.any((pressure[:first] > 1e-4) & (converged[:first] | (rattlers[:first] < 0.5)))
        else:  # jammed on a final relaxation, the first relaxed state above the jamming pressure
            assert final[first] and converged[first]
            assert not np.any((pressure[:first] > 1e-4) & converged[:first])


def test_a_quenched_gas_starts_every_cycle_before_jamming_at_rest(backend, simulated):
    """quench_until_jamming zeroes v and ω after each relaxation: the first cycle still carries the start's heat
    (the gas meets no contact, so NVE would keep it all), the next cycles that meet no contact end at rest, and
    the dilute phase stays orders of magnitude colder than the start, and the run jams."""
    r = _results("quenched_gas", backend, simulated)
    ke, jammed = r["log_kinetic_energy"], r["log_jammed"].astype(bool)
    start = float(r["start_kinetic_energy"])
    assert start > 0 and ke[0] == pytest.approx(start, rel=1e-12)
    assert np.count_nonzero(ke[1:][~jammed[1:]] == 0.0) >= 5
    assert np.median(ke[~jammed]) < 1e-3 * start and jammed.any()


@pytest.mark.parametrize("name", sorted(suite.SCENARIOS))
def test_every_backend_gives_the_numba_results(backend, name, simulated):
    if backend == "numba":
        pytest.skip("the reference")
    got, want = _results(name, backend, simulated), _in_process(name, "numba")
    assert want and set(want) <= set(got)
    for key in want:
        if backend == "cuda" and key.endswith(("pressure", "log_kinetic_energy")):  # the log's, and the summary's
            np.testing.assert_allclose(got[key], want[key], rtol=1e-13, atol=1e-16)
        elif backend == "lammps" and key.endswith("sliding_fraction"):
            assert np.shape(got[key]) == np.shape(want[key]), key
        elif backend == "lammps" and np.asarray(want[key]).dtype.kind == "f":
            np.testing.assert_allclose(got[key], want[key], rtol=LAMMPS_RTOL, atol=1e-9, err_msg=key)
        else:
            assert np.array_equal(got[key], want[key]), key
