"""benchmarks/switch_damping.py: the branch keeps the checkpoint's state and log, and runs on at its new damping."""

import numpy as np

import jamstress as js
from benchmark_scripts import load_benchmark


def test_a_branch_keeps_the_state_and_the_log_and_runs_on_at_its_own_damping(tmp_path):
    branch = load_benchmark("switch_damping").branch
    start = js.Packing.random(n=32, packing_fraction=0.5, seed=5)
    settings = js.CompressSettings(protocol="frictional", strain_step=2e-3, target_pressure=2.0, viscous_damping=10.0,
                                   viscous_damping_until_jamming=True)
    source = tmp_path / "ck.h5"
    assert js.Compressor(start, js.HertzMindlin(), settings, checkpoint=source).run(stop_after_cycles=20) is None
    before = source.read_bytes()
    target = branch(source, tmp_path / "b" / "branch.ckpt.h5", 1.0)
    assert source.read_bytes() == before  # the source is left as it is
    a, b = js.Simulation.load(source), js.Simulation.load(target)
    assert (a.viscous_damping, b.viscous_damping) == (10.0, 1.0)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.velocities, b.velocities)
    same, switched = js.resume_compress(source), js.resume_compress(target)
    assert switched.settings.viscous_damping == 1.0
    k = 20
    assert np.array_equal(same.log["pressure"][:k], switched.log["pressure"][:k])  # the history is the source's
    assert not np.array_equal(same.log["md_steps"][k:k + 5], switched.log["md_steps"][k:k + 5])  # then γ 1 acts
