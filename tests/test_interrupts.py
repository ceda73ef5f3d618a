"""SIGINT and SIGTERM: a clean stop with a checkpoint, never a crash; the resumed run has the uninterrupted bits."""

import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

import jamstress as js
from interrupted_runs import assert_same_result
from jamstress import interrupts, protocol_engine

JAMSTRESS = str(Path(sys.executable).with_name("jamstress"))
# a frictional run of about 3 s here: 64 disks, strain step 1e-3 to P = 20, relaxed to 1e-5 (the bits of a resumed
# run do not depend on the tolerance)
COMPRESS = ["--n", "64", "--phi0", "0.5", "--strain-step", "1e-3", "--force-tol", "1e-5", "--target-pressure", "20",
            "--mu", "1", "--quiet"]
ENSEMBLE = ["--n", "64", "--phi0", "0.5", "--strain-step", "3e-4", "--force-tol", "1e-5", "--target-pressure", "20",
            "--max-relax-steps", "20000", "--samples", "2", "--workers", "1", "--checkpoint-every", "0.2", "--quiet"]


def _signal_when(cmd, ready, sig, timeout=120.0):
    """Start ``cmd``, send ``sig`` once ``ready()`` is true, return (exit status, stderr)."""
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while not ready() and p.poll() is None and time.time() - t0 < timeout:
        time.sleep(0.05)
    assert p.poll() is None, f"the run ended before the signal: {p.communicate()}"
    p.send_signal(sig)
    out, err = p.communicate(timeout=timeout)
    return p.returncode, err


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    d = tmp_path_factory.mktemp("reference")
    subprocess.run([JAMSTRESS, "compress", *COMPRESS, "--out", str(d / "p.h5")], check=True, capture_output=True)
    subprocess.run([JAMSTRESS, "ensemble", *ENSEMBLE, "--out", str(d / "ens")], check=True, capture_output=True)
    return d


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_to_compress_checkpoints_then_resume_gives_the_uninterrupted_bits(tmp_path, uninterrupted, sig):
    out = tmp_path / "p.h5"
    ckpt = Path(f"{out}.ckpt.h5")
    cmd = [JAMSTRESS, "compress", *COMPRESS, "--checkpoint-every", "0.2", "--out", str(out)]
    status, err = _signal_when(cmd, ckpt.exists, sig)
    assert status == 128 + sig, err
    assert f"interrupted by {sig.name}: checkpoint {ckpt}; resume with: jamstress compress" in err
    assert err.rstrip().endswith("--resume") and "Traceback" not in err
    assert ckpt.exists() and not out.exists()
    subprocess.run(cmd + ["--resume"], check=True, capture_output=True)
    assert_same_result(out, uninterrupted / "p.h5")
    assert not ckpt.exists()


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signal_to_ensemble_checkpoints_the_running_sample_then_rerun_gives_the_uninterrupted_bits(
        tmp_path, uninterrupted, sig):
    out = tmp_path / "ens"
    ckpt = out / "frictional" / "sample_000.ckpt.h5"
    cmd = [JAMSTRESS, "ensemble", *ENSEMBLE, "--out", str(out)]
    status, err = _signal_when(cmd, ckpt.exists, sig)
    assert status == 128 + sig, err
    assert f"interrupted by {sig.name}" in err and "wrote their checkpoints" in err and "Traceback" not in err
    assert ckpt.exists() and not (out / "frictional" / "sample_001.h5").exists()
    subprocess.run(cmd, check=True, capture_output=True)
    for k in (0, 1):
        assert_same_result(out / "frictional" / f"sample_{k:03d}.h5", uninterrupted / "ens" / "frictional" / f"sample_{k:03d}.h5")


def test_relaxation_chunks_keep_every_bit(monkeypatch):
    """A relaxation in chunks of 1000 steps (the smallest) gives the bits of one call per relaxation."""
    p = js.Packing.random(n=64, packing_fraction=0.5, seed=3)
    settings = dict(strain_step=1e-3, force_tol=1e-6, target_pressure=20.0, max_relax_steps=50_000)
    model = js.HertzMindlin(mu=1.0)
    whole = js.compress(p, model, **settings)
    monkeypatch.setattr(protocol_engine, "RELAX_CHUNK_PARTICLE_STEPS", 1)
    chunked = js.compress(p, model, **settings)
    assert max(whole.log["md_steps"]) > 3000  # relaxations longer than a chunk
    assert np.array_equal(whole.packing.positions, chunked.packing.positions)
    for name in whole.log:
        assert np.array_equal(whole.log[name], chunked.log[name]), name


def test_interrupted_compressor_goes_back_to_its_last_cycle_and_run_again_continues(monkeypatch):
    """A signal during a relaxation: Interrupted, the state of the last finished cycle, and ``run`` again gives
    the uninterrupted result bit for bit (in-process, with a signal sent by a timer)."""
    p = js.Packing.random(n=64, packing_fraction=0.5, seed=3)
    settings = js.CompressSettings(strain_step=1e-3, force_tol=1e-6, target_pressure=20.0)
    model = js.HertzMindlin(mu=1.0)
    reference = js.Compressor(p, model, settings).run()
    monkeypatch.setattr(protocol_engine, "RELAX_CHUNK_PARTICLE_STEPS", 1)
    runner = js.Compressor(p, model, settings)
    sent = []

    def progress(row):
        if row["cycle"] == 40 and not sent:
            sent.append(True)
            signal.raise_signal(signal.SIGINT)  # recorded now, acted on at the next chunk or cycle

    runner.progress = progress
    with pytest.raises(interrupts.Interrupted) as stop:
        runner.run()
    assert stop.value.signum == signal.SIGINT and stop.value.exit_status == 130
    assert runner.cycle == 40 and len(runner.log["pressure"]) == 40
    runner.progress = None
    result = runner.run()
    assert np.array_equal(result.packing.positions, reference.packing.positions)
    assert np.array_equal(result.log["pressure"], reference.log["pressure"])
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handlers given back


def test_sigint_inside_a_numba_kernel_is_a_keyboard_interrupt_not_a_crash(tmp_path):
    """The crash this module exists for: SIGINT while ``Simulation.run`` is inside its kernel (which returns a
    NamedTuple) used to end the process with SIGSEGV; now it is an ordinary KeyboardInterrupt after the kernel."""
    script = tmp_path / "run.py"
    script.write_text(textwrap.dedent("""
        import os, signal, threading, time
        import jamstress as js
        p = js.Packing.random(n=400, packing_fraction=0.5, seed=1)
        sim = js.Simulation(p, js.HertzMindlin(), dt=2e-4)
        sim.run(10)
        threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
        try:
            while True:
                sim.run(200)
        except KeyboardInterrupt:
            print("KeyboardInterrupt at step", sim.step)
    """))
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, (done.returncode, done.stderr[-2000:])
    assert "KeyboardInterrupt at step" in done.stdout


@pytest.mark.lammps
@pytest.mark.parametrize("ranks", [1, pytest.param(2, marks=pytest.mark.validation)])
def test_signal_to_a_lammps_backend_compress_checkpoints_and_the_resumed_run_ends_on_target(tmp_path, ranks):
    """The LAMMPS backend stops after the cycle in progress on every rank, with its restart-file checkpoint;
    a resumed LAMMPS run is not bitwise the uninterrupted one (README), so the resumed run is checked to go on
    from the checkpoint's cycle and end relaxed at or above its target (a 64-disk packing may keep its relaxed
    overshoot when settling would unjam it, as protocols.Compressor does)."""
    lammps_runner = pytest.importorskip("lammps_runner")
    if not lammps_runner.lammps_available():
        pytest.skip("LAMMPS (pip install lammps mpich) is not available")
    out = tmp_path / "p.h5"
    ckpt = Path(f"{out}.ckpt.h5")
    cmd = [JAMSTRESS, "compress", *COMPRESS, "--backend", "lammps", "--lever-arm", "lammps", "--ranks", str(ranks),
           "--checkpoint-every", "0.2", "--out", str(out)]
    cmd.remove("--quiet")  # the launcher passes a signal on at the next log row
    cmd[cmd.index("--strain-step") + 1] = "3e-3"  # a third of the cycles: LAMMPS takes about 10 s here, not 20
    status, err = _signal_when(cmd, ckpt.exists, signal.SIGINT)
    assert status == 130, err
    assert f"interrupted by SIGINT: checkpoint {ckpt}" in err and "Traceback" not in err
    assert ckpt.exists() and not out.exists()
    stopped_at = len(js.read_compression_log(ckpt)["pressure"])
    subprocess.run(cmd + ["--resume"], check=True, capture_output=True)
    s = js.Packing.load(out).metadata["compression"]
    log = js.read_compression_log(out)
    assert s["relaxed"] and s["pressure"] >= 0.99 * 20.0 and len(log["pressure"]) > stopped_at > 0
