"""Ensembles: seeds, manifest, resume after a kill, retries, the Dask path equal to the local pool bit for bit."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import jamstress as js
from jamstress.ensemble import (Manifest, _progress_state, ensemble_spec, run_ensembles, run_sample, sample_paths,
                                sample_seed)
from jamstress.errors import JamstressError
from jamstress.protocols import Compressor

TINY = {"packing": {"n": 16, "packing_fraction": 0.5},
        "compress": {"strain_step": 5e-3, "target_pressure": 1.0, "force_tol": 1e-6}}


def tiny_spec(protocol="frictional", samples=2, **kw):
    return ensemble_spec(samples=samples, master_seed=kw.pop("master_seed", 3), packing=TINY["packing"],
                         compress={**TINY["compress"], "protocol": protocol, **kw})


def same_packing(a: Path, b: Path) -> bool:
    pa, pb = js.Packing.load(a), js.Packing.load(b)
    arrays = ("positions", "velocities", "omegas")
    return (pa.box == pb.box and all(np.array_equal(getattr(pa, k), getattr(pb, k)) for k in arrays)
            and np.array_equal(pa.contacts.i, pb.contacts.i) and np.array_equal(pa.contacts.spring, pb.contacts.spring)
            and np.array_equal(pa.contacts.force, pb.contacts.force))


def test_sample_seeds_are_distinct_reproducible_and_protocol_independent(tmp_path):
    seeds = [sample_seed(7, i) for i in range(200)]
    assert len(set(seeds)) == 200 and all(0 <= s < 2**31 for s in seeds)
    assert seeds == [sample_seed(7, i) for i in range(200)]
    assert sample_seed(8, 0) != sample_seed(7, 0)
    m = Manifest(tmp_path)
    m.add(tiny_spec("frictional"))
    m.add(tiny_spec("frictionless-until-jamming"))
    by = {(s["protocol"], s["index"]): s["seed"] for s in m.samples()}
    assert by[("frictional", 1)] == by[("frictionless-until-jamming", 1)] == sample_seed(3, 1)


def test_local_pool_and_dask_local_cluster_give_the_same_bits(tmp_path):
    pytest.importorskip("dask.distributed")
    specs = [tiny_spec("frictional"), tiny_spec("frictionless-until-jamming")]
    local = run_ensembles(specs, tmp_path / "local", workers=2)
    dask = run_ensembles(specs, tmp_path / "dask", workers=2, scheduler="local")
    for proto in ("frictional", "frictionless-until-jamming"):
        a, b = local.files(proto), dask.files(proto)
        assert len(a) == len(b) == 2
        for fa, fb in zip(a, b):
            assert same_packing(fa, fb)
        assert [s["summary"]["md_steps"] for s in sorted(local.samples(proto), key=lambda s: s["index"])] == \
               [s["summary"]["md_steps"] for s in sorted(dask.samples(proto), key=lambda s: s["index"])]
    # the protocols differ, and the relaxed states meet the tolerance
    pf = [js.Packing.load(f).packing_fraction for f in local.files("frictional")]
    pl = [js.Packing.load(f).packing_fraction for f in local.files("frictionless-until-jamming")]
    assert pf != pl
    for s in local.samples():
        assert s["status"] == "done" and s["attempts"] == 1
        summary = s["summary"]
        assert summary["max_force"] < 1e-6 and summary["max_torque"] < 1e-6 and summary["pressure"] >= 0.99
        assert summary["on_target"] == (abs(summary["pressure"] - 1.0) <= 0.01)


def test_finished_samples_are_not_recomputed_and_interrupted_ones_resume_bitwise(tmp_path):
    spec = tiny_spec(samples=3)
    reference = run_ensembles([spec], tmp_path / "ref", workers=1)
    out = tmp_path / "run"
    # state after a kill: sample 0 finished, sample 1 part-way (checkpoint only), sample 2 not started
    run_sample({"spec": spec.model_dump(mode="json"), "index": 0, "outdir": str(out)})
    first = sample_paths(out, "frictional", 0)["file"]
    stamp = first.stat().st_mtime_ns
    p1 = sample_paths(out, "frictional", 1)
    seed = sample_seed(spec.master_seed, 1)
    packing = js.Packing.random(n=16, packing_fraction=0.5, seed=seed)
    settings = spec.compress.model_copy(update={"seed": seed})
    assert Compressor(packing, spec.model.build(), settings, checkpoint=p1["checkpoint"]).run(stop_after_cycles=20) is None
    assert p1["checkpoint"].exists() and not p1["file"].exists()
    manifest = run_ensembles([spec], out, workers=2)
    assert first.stat().st_mtime_ns == stamp  # not recomputed, not rewritten
    assert not p1["checkpoint"].exists()
    for a, b in zip(reference.files("frictional"), manifest.files("frictional")):
        assert same_packing(a, b)
    assert [s["status"] for s in manifest.samples()] == ["done"] * 3
    # a rerun of a finished ensemble does nothing
    again = run_ensembles([spec], out, workers=2)
    assert first.stat().st_mtime_ns == stamp and len(again.files("frictional")) == 3


def test_manifest_refuses_other_parameters_and_extends_sample_count(tmp_path):
    run_ensembles([tiny_spec(samples=1)], tmp_path, workers=1)
    with pytest.raises(JamstressError, match=r"compress.strain_step = 0.004: .*made with 0.005"):
        run_ensembles([tiny_spec(samples=1, strain_step=4e-3)], tmp_path, workers=1)
    manifest = run_ensembles([tiny_spec(samples=2)], tmp_path, workers=1)
    assert len(manifest.files("frictional")) == 2


def test_worker_warnings_reach_the_driver_each_text_once(tmp_path):
    """γ_n = 2e4 at dt = 2e-4 trips the time-step warning (same text for every sample), a 20-step final
    relaxation the not-relaxed warning (its own numbers per sample): both reach the driver from the
    worker processes, the repeated text once, and the manifest keeps each sample's messages."""
    spec = ensemble_spec(samples=2, master_seed=3, packing=TINY["packing"], model={"gamma_n": 2e4},
                         compress={**TINY["compress"], "protocol": "frictional", "max_relax_steps": 20,
                                   "final_relax_steps": 20, "settle": False})
    with pytest.warns(RuntimeWarning) as record:
        run_ensembles([spec], tmp_path, workers=2)
    texts = [str(w.message) for w in record]
    assert sum("Verlet stability bound" in t for t in texts) == 1
    unrelaxed = sorted(t.split(":")[0] for t in texts if "final state not relaxed" in t)
    assert unrelaxed == ["sample frictional/000", "sample frictional/001"]
    for entry in Manifest(tmp_path).samples():
        assert not entry["summary"]["relaxed"] and len(entry["summary"]["warnings"]) == 2


def test_failing_sample_is_retried_then_marked_failed_and_retried_on_rerun(tmp_path):
    spec = tiny_spec(samples=1, max_cycles=3)
    with pytest.raises(JamstressError, match=r"1 sample\(s\) failed after 2 attempts.*max_cycles = 3"):
        run_ensembles([spec], tmp_path, workers=1, retries=1)
    entry = Manifest(tmp_path).samples()[0]
    assert entry["status"] == "failed" and entry["attempts"] == 2 and len(entry["errors"]) == 2
    with pytest.raises(JamstressError, match="failed after 1 attempts"):
        run_ensembles([spec], tmp_path, workers=1, retries=0)
    assert Manifest(tmp_path).samples()[0]["attempts"] == 1  # reset by the rerun, then tried once


def _ensemble_cli(out: Path, samples: int) -> list[str]:
    return [sys.executable, "-m", "jamstress.cli", "ensemble", "--out", str(out), "--n", "40", "--samples",
            str(samples), "--phi0", "0.5", "--strain-step", "2e-3", "--target-pressure", "2", "--force-tol", "1e-6",
            "--workers", "2", "--checkpoint-every", "0.2", "--quiet"]


def test_cli_ensemble_killed_with_sigkill_resumes_without_losing_or_redoing_samples(tmp_path):
    """kill -9 of the whole process group mid-run, rerun: same files as an uninterrupted run."""
    out = tmp_path / "runs"
    proc = subprocess.Popen(_ensemble_cli(out, 3), start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    deadline = time.time() + 300
    ckpts = []
    while time.time() < deadline:
        ckpts = list(out.glob("frictional/*.ckpt.h5"))
        if ckpts:
            break
        time.sleep(0.2)
    assert ckpts, "no checkpoint written before the kill"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    interrupted = {p.name.replace(".ckpt", "") for p in out.glob("frictional/*.ckpt.h5")}
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("frictional/sample_???.h5")}
    done = subprocess.run(_ensemble_cli(out, 3), capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    after = {p.name: p.stat().st_mtime_ns for p in out.glob("frictional/sample_???.h5")}
    assert len(after) == 3 and all(after[k] == v for k, v in before.items())
    manifest = json.loads((out / "manifest.json").read_text())
    assert [s["status"] for s in manifest["samples"].values()] == ["done"] * 3
    reference = tmp_path / "reference"
    spec = ensemble_spec(samples=3, master_seed=1, packing={"n": 40, "packing_fraction": 0.5},
                         compress={"strain_step": 2e-3, "target_pressure": 2.0, "force_tol": 1e-6})
    resumed = [p for p in sorted(out.glob("frictional/sample_???.h5")) if p.name not in before]
    assert interrupted and interrupted <= {p.name for p in resumed}
    for path in resumed:
        index = int(path.stem.split("_")[1])
        run_sample({"spec": spec.model_dump(mode="json"), "index": index, "outdir": str(reference)})
        assert same_packing(path, sample_paths(reference, "frictional", index)["file"])


def test_skipped_samples_are_not_run_nor_counted_in_the_progress(tmp_path):
    states = []
    manifest = run_ensembles([tiny_spec("frictional", samples=3)], tmp_path, workers=1, progress=states.append,
                             skip=frozenset({("frictional", 0), ("frictional", 2)}))
    status = {s["index"]: s["status"] for s in manifest.samples("frictional")}
    assert status[1] == "done" and status[0] != "done" and status[2] != "done"
    assert sorted(p.name for p in (tmp_path / "frictional").glob("sample_*.h5")) == ["sample_001.h5"]
    assert {s["total"] for s in states} == {1} and states[-1]["done"] == 1


def test_progress_eta_uses_the_typical_wall_time_until_a_sample_of_its_own_finishes(tmp_path):
    manifest = Manifest(tmp_path)
    manifest.add(tiny_spec("frictional", samples=3))
    scope = manifest.samples("frictional")
    running, queued = scope[:2], scope[2:]
    assert _progress_state(manifest, tmp_path, scope, running, queued, [], workers=2)["eta_s"] is None
    state = _progress_state(manifest, tmp_path, scope, running, queued, [100.0], workers=2)
    assert state["eta_s"] == pytest.approx((100.0 + 2 * 100.0) / 2)  # one queued, two running at 0 s elapsed
    assert (state["done"], state["total"], state["queued"]) == (0, 3, 1) and not state["eta_is_lower_bound"]
    # a running sample past the typical time: its remainder is unknown, counted as zero, and the ETA a lower bound
    progress = sample_paths(tmp_path, "frictional", running[0]["index"])["progress"]
    progress.parent.mkdir(parents=True, exist_ok=True)
    progress.write_text(json.dumps({"elapsed": 150.0}))
    state = _progress_state(manifest, tmp_path, scope, running, queued, [100.0], workers=2)
    assert state["eta_s"] == pytest.approx((100.0 + 0.0 + 100.0) / 2) and state["eta_is_lower_bound"]
