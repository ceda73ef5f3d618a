"""What a user meets first: lazy subpackages, result files readable as the umask says."""

import os
import stat
import subprocess
import sys

import jamstress as js


def test_subpackages_are_reachable_from_the_top_level_import_and_load_lazily():
    code = ("import sys, jamstress as js\n"
            "print(any(m in sys.modules for m in ('finufft', 'numba.cuda', 'jamstress.stress')))\n"
            "print(js.stress.fourier_stress.__name__, js.io.read_lammps.__name__, 'finufft' in sys.modules)\n"
            "print('numba.cuda' in sys.modules, 'stress' in dir(js))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[:3] == ["False", "fourier_stress read_lammps True", "False True"]


def test_result_files_get_the_mode_of_the_umask(tmp_path):
    """Atomic writes (HDF5 and text) used to leave mkstemp's 0600: a shared results folder was unreadable."""
    p = js.Packing.random(n=10, packing_fraction=0.2, seed=1)
    old = os.umask(0o027)
    try:
        h5 = p.save(tmp_path / "p.h5")
        data = js.io.write_lammps_data(p, tmp_path / "p.data")
    finally:
        os.umask(old)
    for path in (h5, data, js.io.mass_file_for(data)):
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o640, path


def test_shipped_data_holds_no_machine_path():
    """docs/ files name their sources (a file name, a repository), never a path on the machine that made them."""
    import json
    import re
    from pathlib import Path

    docs = Path(__file__).resolve().parents[1] / "docs"
    machine = re.compile(r"^(/tmp/|/work/|/root/|/home/|/Users/|[A-Za-z]:\\)")
    found = []

    def walk(value, where):
        if isinstance(value, dict):
            for k, v in value.items():
                walk(v, f"{where}.{k}")
        elif isinstance(value, list):
            for k, v in enumerate(value):
                walk(v, f"{where}[{k}]")
        elif isinstance(value, str) and machine.match(value):
            found.append(f"{where} = {value}")

    files = sorted(docs.glob("*.json"))
    assert files
    for path in files:
        walk(json.loads(path.read_text()), path.name)
    for path in sorted(docs.glob("*.jsonl")):
        for n, line in enumerate(path.read_text().splitlines()):
            walk(json.loads(line), f"{path.name}:{n + 1}")
    assert found == []
