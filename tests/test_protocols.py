"""Compression protocols: convergence to the target, force balance checked independently, jamming, resume."""

import json
import subprocess
import sys

import numpy as np
import pytest

import jamstress as js
import naive
from jamstress.protocols import LOG_FIELDS

# small and quick: a dense random start, large strain steps, low target pressure
FAST = dict(strain_step=2e-3, target_pressure=2.0)


def _start(n=48, seed=2):
    return js.Packing.random(n=n, packing_fraction=0.5, seed=seed)


@pytest.fixture(scope="module")
def frictional(tmp_path_factory):
    res = js.compress(_start(), js.HertzMindlin(), "frictional", **FAST)
    path = res.save(tmp_path_factory.mktemp("c") / "frictional.h5")
    return res, path


def test_reaches_target_pressure_in_balance(frictional):
    res, _ = frictional
    s = res.summary
    assert abs(s["pressure"] - 2.0) <= 0.01 * 2.0
    assert s["max_force"] < 1e-7 and s["max_torque"] < 1e-7 and s["relaxed"]
    assert s["unconverged_cycles"] == 0
    assert s["jamming"]["packing_fraction"] < s["packing_fraction"]
    log = res.log
    settle = s["settle_iterations"]  # settling rows repeat the last cycle number
    steps = np.diff(log["cycle"])
    assert np.all(steps[:len(steps) - settle] == 1) and np.all(steps[len(steps) - settle:] == 0)
    assert log["pressure"][-1] == s["pressure"]


def test_saved_file_is_balanced_by_the_naive_reference(frictional):
    """Recompute every force and torque from the saved positions, radii and springs: all below 1e-7."""
    res, path = frictional
    p = js.Packing.load(path)
    springs = {(int(i), int(j)): s for i, j, s in zip(p.contacts.i, p.contacts.j, p.contacts.spring)}
    f, t, _ = naive.all_forces(p.positions, p.velocities, p.omegas, p.radii, p.masses, p.box, springs,
                               res.model, res.settings.dt, update=False)
    assert np.hypot(f[:, 0], f[:, 1]).max() < 1e-7
    assert np.abs(t).max() < 1e-7
    pressure = sum(np.dot(fc, naive.min_image(p.positions[i] - p.positions[j], p.box))
                   for i, j, fc in zip(p.contacts.i, p.contacts.j, p.contacts.force)) / (2 * p.area)
    assert abs(pressure - res.summary["pressure"]) <= 1e-9 * pressure
    log = js.read_compression_log(path)
    assert np.array_equal(log["pressure"], res.log["pressure"])
    meta = json.loads(__import__("h5py").File(path)["/"].attrs["metadata"])
    assert meta["compression"]["protocol"] == "frictional"


def test_jamming_criterion_first_relaxed_state_with_pressure():
    res = js.compress(_start(seed=3), js.HertzMindlin(), "frictionless-until-jamming", **FAST)
    log, jam = res.log, res.summary["jamming"]
    k = int(np.argmax(log["jammed"]))
    assert log["pressure"][k] > res.settings.jamming_pressure >= log["pressure"][:k].max()
    assert jam["cycle"] == log["cycle"][k] and jam["packing_fraction"] == log["packing_fraction"][k]
    # frictionless until jamming: no tangential force before, friction back afterwards
    assert np.all(log["sliding_fraction"][:k + 1] == 0)
    assert 3.0 <= jam["z_mechanical"] <= 4.5  # near the frictionless isostatic value 4 (finite size)
    assert res.model.mu == 0.5
    s = res.summary
    assert abs(s["pressure"] - 2.0) <= 0.02 and s["max_force"] < 1e-7


def test_agitation_kicks_only_before_jamming():
    amplitude = 1e-4
    start = _start(n=32, seed=5)
    runner = js.Compressor(start, js.HertzMindlin(), js.CompressSettings(protocol="agitated",
                                                                        agitation_amplitude=amplitude, **FAST))
    kicked = []

    class Recording:  # the protocol's random generator, noting the cycle of every kick
        def __init__(self, rng):
            self.rng = rng
            self.bit_generator = rng.bit_generator  # its state goes into checkpoints and the cycle mark

        def standard_normal(self, shape):
            kicked.append(runner.cycle)
            return self.rng.standard_normal(shape)

    runner.rng = Recording(runner.rng)
    res = runner.run()
    log = res.log
    k = int(np.argmax(log["jammed"]))
    jam_cycle = res.summary["jamming"]["cycle"]
    assert k > 10 and kicked == list(range(0, jam_cycle, 10))
    # the first kick (cycle 0, no contact yet) gives ½ Σ m <v²> = amplitude² Σ m on average
    expected = amplitude**2 * start.masses.sum()
    assert 0.3 * expected < log["kinetic_energy"][0] < 3 * expected
    assert js.compress(start, js.HertzMindlin(), "frictional", **FAST).log["kinetic_energy"][0] == 0.0
    assert abs(res.summary["pressure"] - 2.0) <= 0.02


def test_bad_settings_name_the_key():
    with pytest.raises(js.JamstressError, match="strain_step = -1"):
        js.compress(_start(), js.HertzMindlin(), "frictional", strain_step=-1)
    with pytest.raises(js.JamstressError, match="protocol = 'slow'"):
        js.compress(_start(), js.HertzMindlin(), "slow")
    with pytest.raises(js.JamstressError, match="colour"):
        js.compress(_start(), js.HertzMindlin(), "frictional", colour=1)


RESUME_SCRIPT = """
import sys, numpy as np, jamstress as js
from jamstress.protocols import Compressor
res = Compressor.resume(sys.argv[1]).run()
np.savez(sys.argv[2], positions=res.packing.positions, velocities=res.packing.velocities,
         omegas=res.packing.omegas, spring=res.packing.contacts.spring, pressure=res.log["pressure"])
"""


@pytest.mark.parametrize("protocol", ["frictionless-until-jamming", "agitated"])
def test_resume_in_a_fresh_process_is_bitwise_identical(tmp_path, protocol):
    start = _start(n=32, seed=5)
    options = dict(FAST, agitation_amplitude=1e-4)
    whole = js.compress(start, js.HertzMindlin(), protocol, **options)
    settings = js.CompressSettings(protocol=protocol, **options)
    part = js.Compressor(start, js.HertzMindlin(), settings, checkpoint=tmp_path / "ck.h5")
    k = whole.summary["jamming"]["cycle"] - 2  # stop just before jamming: the friction switch comes after resuming
    assert part.run(stop_after_cycles=k) is None
    script = tmp_path / "resume.py"
    script.write_text(RESUME_SCRIPT)
    subprocess.run([sys.executable, str(script), str(tmp_path / "ck.h5"), str(tmp_path / "out.npz")], check=True)
    got = np.load(tmp_path / "out.npz")
    assert np.array_equal(got["positions"], whole.packing.positions)
    assert np.array_equal(got["velocities"], whole.packing.velocities)
    assert np.array_equal(got["omegas"], whole.packing.omegas)
    assert np.array_equal(got["spring"], whole.packing.contacts.spring)
    assert np.array_equal(got["pressure"], whole.log["pressure"])


def test_a_final_state_that_did_not_relax_is_flagged_and_warned():
    """With the final relaxation capped far too short, the pressure reaches the target but the forces
    do not balance: the summary says ``relaxed`` False (max |F| or |τ| ≥ force_tol) and run warns."""
    with pytest.warns(RuntimeWarning, match="final state not relaxed"):
        res = js.compress(_start(n=32, seed=4), js.HertzMindlin(), "frictional", max_relax_steps=20,
                          final_relax_steps=20, settle=False, **FAST)
    s = res.summary
    assert s["pressure"] >= 2.0 and not s["relaxed"]
    assert max(s["max_force"], s["max_torque"]) >= res.settings.force_tol


@pytest.mark.parametrize("relaxed_jamming", [True, False])
def test_capped_relaxations_end_in_a_relaxed_state_on_target(relaxed_jamming):
    """A short relaxation cap (finite-rate compression): the final state is still relaxed to the
    tolerance (final_relax_steps), the pressure on target, and jamming is read as configured."""
    res = js.compress(_start(n=32, seed=4), js.HertzMindlin(), "frictionless-until-jamming", max_relax_steps=300,
                      final_relax_steps=2_000_000, jamming_requires_relaxed=relaxed_jamming, force_tol=1e-6, **FAST)
    s, log = res.summary, res.log
    assert s["unconverged_cycles"] > 0 and log["md_steps"].max() > 301  # the cap was hit, the final relax was longer
    assert s["max_force"] < 1e-6 and s["max_torque"] < 1e-6 and bool(log["converged"][-1]) and s["relaxed"]
    assert s["pressure"] >= 0.99 * 2.0 and s["on_target"] == (abs(s["pressure"] - 2.0) <= 0.02)
    first = int(np.argmax(log["jammed"]))
    assert log["jammed"][first] and log["pressure"][first] > 1e-4
    if relaxed_jamming:
        assert log["converged"][first]
    else:
        assert log["converged"][first] or log["rattler_fraction"][first] < 0.5
        early = (log["pressure"][:first] > 1e-4) & (log["rattler_fraction"][:first] < 0.5)
        assert not early.any()
    pk = res.packing
    assert pk.metadata["compression"]["jamming"]["cycle"] == log["cycle"][first]


def test_progress_reports_every_log_row_including_the_final_relaxation_and_settling():
    """Settling at large N takes minutes per relaxation: each one reaches ``progress`` as a cycle does."""
    rows = []
    settings = js.CompressSettings(protocol="frictionless-until-jamming", max_relax_steps=300,
                                   final_relax_steps=2_000_000, force_tol=1e-6, **FAST)
    res = js.Compressor(_start(n=32, seed=4), js.HertzMindlin(), settings, progress=rows.append).run()
    log, settle = res.log, [r for r in rows if r["phase"] == "settle"]
    summary = res.summary  # a failed settle records the kept overshoot once more, unreported
    restored = int(summary["settle_iterations"] > 0 and not summary["on_target"])
    assert len(rows) == len(log["pressure"]) - restored
    assert [r["pressure"] for r in rows] == list(log["pressure"][:len(rows)])
    assert [r["md_steps"] for r in rows] == list(log["md_steps"][:len(rows)])
    assert len(settle) >= 2 and max(r["md_steps"] for r in settle) > 301  # the final relaxation, past the cap
    assert settle[-1]["settle_iterations"] == summary["settle_iterations"]
    assert [r["elapsed"] for r in rows] == sorted(r["elapsed"] for r in rows) and rows[-1]["elapsed"] <= \
        summary["wall_time_s"]


@pytest.mark.parametrize("protocol", ["frictional", "frictionless-until-jamming", "agitated"])
def test_sparse_stepping_leaves_every_protocol_bitwise_unchanged(monkeypatch, protocol):
    """The serial engine's active-set stepping (exact by construction) against the plain loop,
    through deformations, the friction switch, agitation kicks and settling."""
    runs, sparse_steps = [], []
    settings = js.CompressSettings(protocol=protocol, **FAST, agitation_amplitude=1e-4)
    for window in (js.simulation.ACTIVE_WINDOW, 0):
        monkeypatch.setattr(js.simulation, "ACTIVE_WINDOW", window)
        compressor = js.Compressor(_start(n=40, seed=7), js.HertzMindlin(), settings)
        runs.append(compressor.run())
        sparse_steps.append(compressor.sim.sparse_steps)
    sparse, plain = runs
    assert sparse_steps[0] > 0 and sparse_steps[1] == 0
    for name in ("positions", "velocities", "omegas"):
        assert getattr(sparse.packing, name).tobytes() == getattr(plain.packing, name).tobytes(), name
    assert sparse.packing.contacts.spring.tobytes() == plain.packing.contacts.spring.tobytes()
    for name in LOG_FIELDS:
        assert np.array_equal(sparse.log[name], plain.log[name]), name


def test_stopping_without_a_checkpoint_and_running_on_equals_one_run():
    settings = js.CompressSettings(protocol="frictional", **FAST)
    whole = js.compress(_start(n=32, seed=5), js.HertzMindlin(), "frictional", **FAST)
    part = js.Compressor(_start(n=32, seed=5), js.HertzMindlin(), settings)
    assert part.run(stop_after_cycles=5) is None and part.cycle == 5
    rest = part.run()
    assert rest.packing.positions.tobytes() == whole.packing.positions.tobytes()
    assert np.array_equal(rest.log["pressure"], whole.log["pressure"])


def test_viscous_damping_until_jamming_switches_off_exactly_at_jamming():
    """The cold-dilute-phase option: the log follows the run damped throughout up to the jamming cycle and
    leaves it right after; the run ends in pure NVE. Without a damping to switch off it is a one-line error."""
    start = _start(n=32, seed=5)
    damped = js.compress(start, js.HertzMindlin(mu=1.0), "frictional", viscous_damping=10.0, **FAST)
    runner = js.Compressor(start, js.HertzMindlin(mu=1.0), js.CompressSettings(
        viscous_damping=10.0, viscous_damping_until_jamming=True, **FAST))
    switched = runner.run()
    k = switched.summary["jamming"]["cycle"]
    assert k == damped.summary["jamming"]["cycle"] and 5 < k < len(switched.log["pressure"]) - 2
    assert np.array_equal(switched.log["pressure"][:k], damped.log["pressure"][:k])
    assert not np.array_equal(switched.log["pressure"][k:k + 3], damped.log["pressure"][k:k + 3])
    assert runner.sim.viscous_damping == 0.0 and switched.summary["relaxed"]
    with pytest.raises(js.JamstressError, match=r"^viscous_damping_until_jamming = True: needs a viscous_damping > 0"):
        js.compress(start, js.HertzMindlin(), "frictional", viscous_damping_until_jamming=True, **FAST)


def test_creep_damping_takes_over_at_the_first_capped_relaxation_and_resumes_bitwise(tmp_path):
    """The strongly damped dilute phase, then a weaker rate from the first relaxation that stops at the cap: the
    log follows the run damped throughout up to that cycle and leaves it after; a run interrupted after the
    switch resumes to the same bits. Without a damping to replace it is a one-line error."""
    start = _start(n=32, seed=5)
    options = dict(FAST, viscous_damping=10.0, viscous_damping_until_jamming=True, max_relax_steps=400,
                   final_relax_steps=10**6)
    damped = js.compress(start, js.HertzMindlin(mu=1.0), "frictional", **options)
    settings = js.CompressSettings(**options, creep_damping=1.0)
    crept = js.compress(start, js.HertzMindlin(mu=1.0), "frictional", **options, creep_damping=1.0)
    capped = np.flatnonzero(~np.asarray(damped.log["converged"], dtype=bool))
    k = int(damped.log["cycle"][capped[0]])
    assert crept.summary["creep"] == {"packing_fraction": damped.log["packing_fraction"][capped[0]], "cycle": k}
    assert k < crept.summary["jamming"]["cycle"]
    assert np.array_equal(crept.log["pressure"][:k], damped.log["pressure"][:k])
    assert not np.array_equal(crept.log["md_steps"][k:k + 3], damped.log["md_steps"][k:k + 3])
    part = js.Compressor(start, js.HertzMindlin(mu=1.0), settings, checkpoint=tmp_path / "ck.h5")
    assert part.run(stop_after_cycles=k + 2) is None and part.creep["cycle"] == k
    resumed = js.resume_compress(tmp_path / "ck.h5")
    assert resumed.packing.positions.tobytes() == crept.packing.positions.tobytes()
    assert resumed.summary["creep"] == crept.summary["creep"]
    with pytest.raises(js.JamstressError, match=r"^creep_damping = 1.0: needs a viscous_damping > 0 to replace"):
        js.compress(start, js.HertzMindlin(), "frictional", creep_damping=1.0, **FAST)


def test_a_branch_refuses_a_checkpoint_past_jamming(tmp_path):
    start = _start(n=32, seed=5)
    options = dict(FAST, target_pressure=50.0, viscous_damping=10.0, viscous_damping_until_jamming=True)
    settings = js.CompressSettings(**options)
    whole = js.compress(start, js.HertzMindlin(mu=1.0), "frictional", **options)
    part = js.Compressor(start, js.HertzMindlin(mu=1.0), settings, checkpoint=tmp_path / "ck.h5")
    assert part.run(stop_after_cycles=whole.summary["jamming"]["cycle"] + 1) is None and part.jammed
    with pytest.raises(js.JamstressError, match="jammed or past its creep_damping switch"):
        js.protocols.branch_checkpoint(tmp_path / "ck.h5", tmp_path / "b.ckpt.h5", viscous_damping=1.0)
    assert not (tmp_path / "b.ckpt.h5").exists()
