"""benchmarks/fidelity_campaign.py: its levers and plan name real cells, its summaries of a log are right, and a cell
is claimed by one process at a time."""

import numpy as np
import pytest

import jamstress as js
from benchmark_scripts import load_benchmark


@pytest.fixture(scope="module")
def campaign():
    return load_benchmark("fidelity_campaign")


def test_every_lever_names_a_cell_and_a_protocol(campaign):
    for name, *keys in campaign.LEVERS:
        for key in keys:
            cell, protocol = key.removeprefix("scaling:").split("/")
            assert protocol in js.scaling.PROTOCOL_NAMES, (name, key)
            if not key.startswith("scaling:"):
                assert cell in campaign.CELLS, (name, key)


def test_difference_is_the_change_of_the_means_with_the_combined_standard_error(campaign):
    a = [{"phi": 0.80}, {"phi": 0.82}]
    b = [{"phi": 0.83}, {"phi": 0.85}, {"phi": 0.84}]
    err = np.hypot(np.std([0.80, 0.82], ddof=1) / np.sqrt(2), np.std([0.83, 0.85, 0.84], ddof=1) / np.sqrt(3))
    assert campaign._difference(a, b, "phi") == f"{0.84 - 0.81:+.4f} ± {err:.4f}"
    assert campaign._difference(a[:1], b, "phi") == f"{0.84 - 0.80:+.4f}"  # one sample: no error
    assert campaign._difference(a, [{"phi": None}], "phi") == "—"  # a sample that never jammed


def test_the_dilute_phase_and_the_jamming_state_are_read_from_the_log(campaign, tmp_path):
    start = js.Packing.random(n=48, packing_fraction=0.55, seed=2)
    res = js.compress(start, js.HertzMindlin(), "frictional", strain_step=2e-3, target_pressure=2.0)
    path = res.save(tmp_path / "c.h5")
    summaries = campaign.log_summaries(path, jamming_pressure=1e-4)
    gas = summaries["gas"]
    log = js.read_compression_log(path)
    phi = np.asarray(log["packing_fraction"])
    unjammed = ~np.asarray(log["jammed"], dtype=bool)
    for a in campaign.GAS_WINDOWS:
        m = (phi >= a) & (phi < a + 0.005) & unjammed
        if not m.any():
            assert f"{a:.2f}" not in gas
            continue
        row = gas[f"{a:.2f}"]
        assert row["kinetic_energy_per_disk"] == pytest.approx(np.median(np.asarray(log["kinetic_energy"])[m]) / 48)
        assert row["z"] == pytest.approx(np.mean(np.asarray(log["z"])[m]))
    assert gas, "the run crosses at least one window below jamming"
    first = int(np.argmax(~unjammed))
    assert not unjammed[first] and unjammed[:first].all()
    at_jamming = summaries["at_jamming"]
    for name in ("z_mechanical", "rattler_fraction", "sliding_fraction", "pressure"):
        assert at_jamming[name] == np.asarray(log[name])[first]
    assert at_jamming["pressure"] > 1e-4  # the jamming rule: the first relaxed state with P > 1e-4


def test_a_cell_is_claimed_by_one_process_and_never_while_another_runs_its_samples(campaign, tmp_path, monkeypatch):
    import fcntl

    monkeypatch.setattr(campaign, "RUNS", tmp_path)
    cell = "n200-paper-mu1-visco"
    with campaign._claim(cell) as first:
        with campaign._claim(cell) as second:  # another open file: flock refuses it as it would another process
            assert first and not second
    with campaign._claim(cell) as again:
        assert again  # released
    lock = tmp_path / cell / "frictional" / "sample_001.lock"
    lock.parent.mkdir(parents=True)
    with open(lock, "w") as held:  # a `queue` or `run` of this cell, running sample 1
        fcntl.flock(held, fcntl.LOCK_EX)
        with campaign._claim(cell) as mine:
            assert not mine
    with campaign._claim(cell) as mine:
        assert mine


def test_status_marks_the_running_and_the_next_plan_items_and_lists_samples_in_flight(campaign, tmp_path,
                                                                                    monkeypatch):
    import fcntl
    import json

    monkeypatch.setattr(campaign, "RUNS", tmp_path)
    monkeypatch.setattr(campaign, "RECORDS", tmp_path / "none.json")  # nothing recorded
    (first, protocol, _), (second, *_), *_ = campaign.PLAN
    folder = tmp_path / first / protocol
    folder.mkdir(parents=True)
    progress = {"cycle": 7, "packing_fraction": 0.8123, "pressure": 2.5e-5, "jammed": False}
    (folder / "sample_000.progress.json").write_text(json.dumps(progress))
    with open(folder / "sample_000.lock", "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX)
        lines = campaign.status()
        assert lines[0].endswith("0/1 recorded running") and lines[1].endswith("recorded next")
        assert lines[-1] == (f"  {first}/{protocol}/sample_000 (held): cycle 7, φ 0.8123, P 2.5e-05, not jammed")
    lines = campaign.status()  # released: resumable, and the first item is next again
    assert lines[0].endswith("0/1 recorded next") and lines[-1].startswith(f"  {first}/{protocol}/sample_000 (idle)")


def test_the_plan_names_cells_and_protocols(campaign):
    for cell, protocol, samples in campaign.PLAN:
        assert cell in campaign.CELLS and protocol in js.scaling.PROTOCOL_NAMES and samples >= 1
    asked = {}
    for cell, protocol, samples in campaign.PLAN:  # a cell comes back only to ask for more samples
        assert samples > asked.get((cell, protocol), 0), (cell, protocol)
        asked[(cell, protocol)] = samples


def test_the_capped_relaxations_are_counted_before_and_after_the_first_jammed_state(campaign):
    # cycles 0-7: capped at 2 and 4 before the first jammed state (5), at 6 after it; a never-jammed log counts all
    log = {"converged": np.array([1, 1, 0, 1, 0, 1, 0, 1]), "jammed": np.array([0, 0, 0, 0, 0, 1, 1, 0]),
           "packing_fraction": np.linspace(0.80, 0.807, 8)}
    assert campaign._capped_relaxations(log) == {"before_jamming": 2, "cycles_before_jamming": 5, "after_jamming": 1,
                                                 "first_packing_fraction": log["packing_fraction"][2]}
    never = {**log, "jammed": np.zeros(8)}
    assert campaign._capped_relaxations(never) == {"before_jamming": 3, "cycles_before_jamming": 8,
                                                   "after_jamming": 0, "first_packing_fraction": log["packing_fraction"][2]}
    relaxed = {**log, "converged": np.ones(8)}
    assert campaign._capped_relaxations(relaxed)["first_packing_fraction"] is None


def test_the_approach_bins_the_cycles_before_the_first_jammed_state(campaign):
    # cycles 0-5 at φ 0.700, 0.702 (bin 0.700), 0.706, 0.708 (bin 0.705), 0.711 (jammed: left out), 0.712
    log = {"packing_fraction": np.array([0.700, 0.702, 0.706, 0.708, 0.711, 0.712]),
           "jammed": np.array([0, 0, 0, 0, 1, 1]), "converged": np.array([1, 0, 1, 1, 1, 1]),
           "kinetic_energy": np.array([2.0, 4.0, 6.0, 10.0, 0.0, 0.0]), "z": np.array([0.1, 0.3, 1.0, 2.0, 3, 3]),
           "z_mechanical": np.array([0.0, 2.0, 3.0, 3.0, 4, 4]), "rattler_fraction": np.array([1, 0.5, 0.2, 0.4, 0, 0])}
    a = campaign._approach(log, n=2)
    assert a["packing_fraction"] == [0.700, 0.705]
    assert a["kinetic_energy_per_disk"] == pytest.approx([1.5, 4.0])  # medians of 2, 4 and 6, 10, over 2 disks
    assert a["capped_fraction"] == pytest.approx([0.5, 0.0])
    assert a["z"] == pytest.approx([0.2, 1.5]) and a["z_mechanical"] == pytest.approx([1.0, 3.0])
    assert a["rattler_fraction"] == pytest.approx([0.75, 0.3])


def test_unrelaxed_jamming_counts_a_capped_state_only_with_a_backbone(campaign):
    # cycle 1: over the threshold but mostly rattlers (a gas of collisions); 2: capped with a backbone; 4: relaxed
    log = {"packing_fraction": np.linspace(0.80, 0.804, 5), "pressure": np.array([1e-6, 2e-4, 3e-4, 5e-5, 4e-4]),
           "converged": np.array([1, 0, 0, 1, 1]), "rattler_fraction": np.array([1.0, 0.8, 0.2, 0.2, 0.1]),
           "jammed": np.array([0, 0, 0, 0, 1])}
    assert campaign._unrelaxed_jamming(log, 1e-4) == {"packing_fraction": log["packing_fraction"][2],
                                                      "relaxed": False, "cycles_to_relaxed_jamming": 2}
    assert campaign._unrelaxed_jamming({**log, "jammed": np.zeros(5)}, 1e-4)["cycles_to_relaxed_jamming"] is None
    assert campaign._unrelaxed_jamming(log, 1e-3) == {}


def test_seed_copies_a_checkpoint_only_where_the_two_cells_runs_agree(campaign, tmp_path, monkeypatch):
    import json

    import h5py
    from jamstress.ensemble import sample_start

    monkeypatch.setattr(campaign, "RUNS", tmp_path / "runs")
    cell, source = "n200-paper-mu1-visco-vd10c1", "n200-paper-mu1-visco-vd10"
    theirs = sample_start(campaign.specs(source, 1, ("frictional",))[0], 0)[1]

    def checkpoint(name, settings, converged):
        path = tmp_path / name
        with h5py.File(path, "w") as f:
            protocol = f.create_group("protocol")
            protocol.attrs.update({"run": "compress", "settings": settings.model_dump_json(),
                                   "state": json.dumps({"jammed": False})})
            f.create_group("engine").attrs["viscous_damping"] = settings.viscous_damping
            f.create_dataset("compression_log/converged", data=np.array(converged))
        return path

    with pytest.raises(SystemExit, match="a relaxation stopped at the cap"):
        campaign.seed(cell, source, checkpoint("capped.h5", theirs, [True, False]))
    with pytest.raises(SystemExit, match="not sample 0 of"):
        campaign.seed(cell, source, checkpoint("other.h5", theirs.model_copy(update={"seed": 7}), [True]))
    with pytest.raises(SystemExit, match="differ in more than creep_damping"):
        campaign.seed(cell, "n200-paper-mu1-visco-vd1", checkpoint("vd1.h5", theirs, [True]))
    target = campaign.seed(cell, source, checkpoint("good.h5", theirs, [True, True]))
    with h5py.File(target) as f:
        settings = js.CompressSettings.model_validate_json(f["protocol"].attrs["settings"])
        assert f["engine"].attrs["viscous_damping"] == 10.0  # γ 10 until the first capped relaxation
    assert settings == theirs.model_copy(update={"creep_damping": 1.0})
    assert target == campaign.sample_paths(tmp_path / "runs" / cell, "frictional", 0)["checkpoint"]
    with pytest.raises(SystemExit, match="has begun already"):
        campaign.seed(cell, source, checkpoint("again.h5", theirs, [True]))


def test_a_probe_is_recorded_beside_the_cells_and_reported(campaign, tmp_path, monkeypatch):
    import json

    monkeypatch.setattr(campaign, "RECORDS", tmp_path / "fidelity.json")
    start = js.Packing.random(n=48, packing_fraction=0.55, seed=2)
    res = js.compress(start, js.HertzMindlin(mu=1.0), "frictional", strain_step=2e-3, target_pressure=2.0)
    path = res.save(tmp_path / "probe.h5")
    rec = campaign.record_probe("a-probe", path, source="a cell's checkpoint", command="python rerun.py")
    stored = json.loads((tmp_path / "fidelity.json").read_text())["probes"]["a-probe"]
    assert stored == json.loads(json.dumps(rec))
    assert rec["packing_fraction"] == res.summary["packing_fraction"] and rec["n"] == 48
    assert rec["jamming_packing_fraction"] == res.summary["jamming"]["packing_fraction"]
    assert rec["at_jamming"]["pressure"] > 1e-4
    row = next(line for line in campaign._probes({"probes": {"a-probe": stored}}) if line.startswith("| a-probe"))
    assert f"{res.summary['packing_fraction']:.4f}" in row and "`python rerun.py`" in row
