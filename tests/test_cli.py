"""The command line: a small compress run end to end, config validation, one-line errors."""

from pathlib import Path

import pytest
from typer.testing import CliRunner

import jamstress as js
from jamstress.cli import app

runner = CliRunner()


def test_compress_command_writes_a_packing(tmp_path):
    out = tmp_path / "p.h5"
    result = runner.invoke(app, ["compress", "--n", "48", "--phi0", "0.5", "--strain-step", "2e-3",
                                 "--target-pressure", "2", "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    p = js.Packing.load(out)
    assert p.n == 48 and len(p.contacts) > 0
    s = p.metadata["compression"]
    assert abs(s["pressure"] - 2.0) <= 0.02 and s["max_force"] < 1e-7
    assert not (tmp_path / "p.h5.ckpt.h5").exists()


def test_compress_takes_the_calibrated_models_constants_from_the_command_line(tmp_path):
    """--kn, --gamma-n, --dt and --max-relax-steps reach the model and the settings stored with the packing."""
    from jamstress import h5

    out = tmp_path / "p.h5"
    result = runner.invoke(app, ["compress", "--n", "32", "--phi0", "0.5", "--strain-step", "2e-3",
                                 "--target-pressure", "2", "--mu", "1", "--kn", "1e5", "--gamma-n", "5e4", "--dt",
                                 "1e-4", "--max-relax-steps", "400000", "--out", str(out), "--quiet"])
    assert result.exit_code == 0, result.output
    model = h5.load_model(out)
    assert (model["kn"], model["gamma_n"], model["mu"]) == (1e5, 5e4, 1.0)
    settings = js.Packing.load(out).metadata["settings"]
    assert (settings["dt"], settings["max_relax_steps"]) == (1e-4, 400000)
    bad = runner.invoke(app, ["compress", "--n", "32", "--dt", "-1", "--out", str(tmp_path / "q.h5"), "--quiet"])
    assert bad.exit_code == 2 and "compress.dt = -1.0" in bad.output and not (tmp_path / "q.h5").exists()


def test_compress_warns_in_one_line_when_the_final_state_is_not_relaxed(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text("[packing]\nn = 32\npacking_fraction = 0.5\nseed = 4\n"
                   "[compress]\nstrain_step = 2e-3\ntarget_pressure = 2.0\nmax_relax_steps = 20\n"
                   "final_relax_steps = 20\nsettle = false\n")
    result = runner.invoke(app, ["compress", "--config", str(cfg), "--out", str(tmp_path / "p.h5"), "--quiet"])
    assert result.exit_code == 0, result.output
    lines = [line for line in result.output.splitlines() if "not relaxed" in line]
    assert len(lines) == 1 and lines[0].startswith("warning: final state not relaxed: max |F| = ")
    assert "RuntimeWarning" not in result.output and not js.Packing.load(tmp_path / "p.h5").metadata[
        "compression"]["relaxed"]


def test_config_file_errors_name_the_key(tmp_path):
    cfg = tmp_path / "run.toml"
    cfg.write_text("[compress]\nstrain_step = -1.0\n")
    result = runner.invoke(app, ["compress", "--config", str(cfg), "--quiet"])
    assert result.exit_code == 2
    assert "compress.strain_step = -1.0" in result.output and "Traceback" not in result.output
    cfg.write_text("[model]\nmu = 0.3\ncolour = 'red'\n")
    result = runner.invoke(app, ["compress", "--config", str(cfg), "--quiet"])
    assert result.exit_code == 2 and "model.colour" in result.output


def test_bad_input_file_is_one_line(tmp_path):
    (tmp_path / "bad.h5").write_bytes(b"not hdf5")
    result = runner.invoke(app, ["export", "lammps", str(tmp_path / "bad.h5"), "-o", str(tmp_path / "x.data")])
    assert result.exit_code == 2
    assert result.output.count("\n") == 1 and "bad.h5" in result.output
    assert not (tmp_path / "x.data").exists()


def test_resume_without_checkpoint_is_an_error(tmp_path):
    result = runner.invoke(app, ["compress", "--out", str(tmp_path / "p.h5"), "--resume", "--quiet"])
    assert result.exit_code == 2 and "no checkpoint" in result.output


def test_reproduce_with_an_unknown_backend_is_one_line_and_runs_nothing(tmp_path):
    result = runner.invoke(app, ["reproduce", "--out", str(tmp_path / "r"), "--backend", "gpu", "--quiet"])
    assert result.exit_code == 2
    assert result.output.count("\n") == 1 and "backend = 'gpu'" in result.output
    assert not (tmp_path / "r" / "runs" / "manifest.json").exists()


@pytest.mark.parametrize("args, error", [
    (["--preset", "huge"], "error: preset = 'huge': expected one of quick, paper (the scaling campaign: jamstress "
                           "scaling run)"),
    (["--preset", "scaling"], "error: preset = 'scaling': the scaling campaign is `jamstress scaling run`"),
    (["--backend", "gpu"], "error: backend = 'gpu'"),
    (["--damping", "coeff_restitution"], "error: model.restitution = None"),
    (["--restitution", "0.3"], "error: model.restitution = 0.3: only the restitution damping"),
])
def test_reproduce_argument_errors_come_before_any_output_and_name_every_choice(tmp_path, args, error):
    """Without --quiet as well: the one error line is all the command prints (no "starting workers…" first)."""
    result = runner.invoke(app, ["reproduce", "--out", str(tmp_path / "r"), *args])
    assert result.exit_code == 2
    assert result.output.count("\n") == 1 and result.output.startswith(error), result.output
    assert not (tmp_path / "r").exists()


def test_reproduce_mu_reaches_the_model_spec_and_a_bad_value_is_one_line(tmp_path):
    result = runner.invoke(app, ["reproduce", "--out", str(tmp_path / "r"), "--mu", "-1", "--gamma-n", "2e4", "--quiet"])
    assert result.exit_code == 2
    assert result.output.count("\n") == 1 and result.output.startswith("error: model.mu = -1.0: ")
    assert not (tmp_path / "r" / "runs" / "manifest.json").exists()


def test_scaling_commit_step_commits_only_the_given_files(tmp_path):
    """--commit is the CLI's: the records it hands over are committed, another staged file stays staged."""
    import subprocess

    from jamstress.cli import _git_commit_paths

    def git(*args):
        return subprocess.run(["git", "-C", str(tmp_path), *args], capture_output=True, text=True, check=True).stdout

    git("init", "-q")
    git("config", "user.email", "t@example.org")
    git("config", "user.name", "t")
    (tmp_path / "records.json").write_text("{}\n")
    (tmp_path / "other.txt").write_text("staged\n")
    git("add", "other.txt")
    _git_commit_paths([tmp_path / "records.json"], "docs/scaling.json: record x")
    assert git("log", "--format=%s") == "docs/scaling.json: record x\n"
    assert git("show", "--name-only", "--format=", "HEAD") == "records.json\n"
    assert git("diff", "--cached", "--name-only") == "other.txt\n"


def test_scaling_commands_report_from_records_and_refuse_a_bad_cell_in_one_line(tmp_path):
    """`jamstress scaling report` writes the campaign's report from a records file alone; a bad cell is one line."""
    import shutil

    records = tmp_path / "scaling.json"
    shutil.copy(Path(__file__).resolve().parents[1] / "docs" / "scaling.json", records)
    result = runner.invoke(app, ["scaling", "report", "--records", str(records)])
    assert result.exit_code == 0, result.output
    md = (tmp_path / "scaling.md").read_text()
    assert md.startswith("# The scaling campaign") and "jamstress scaling run --out runs/scaling" in md
    bad = runner.invoke(app, ["scaling", "run", "--cell", "n5-bogus", "--out", str(tmp_path / "runs")])
    assert bad.exit_code == 2 and bad.output.count("\n") == 1 and bad.output.startswith("error: cell = 'n5-bogus'")
