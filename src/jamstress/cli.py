"""The ``jamstress`` command line (typer). User mistakes print one line and exit with status 2."""

from __future__ import annotations

import math
import sys
import time
import warnings
from collections import deque
from functools import wraps
from pathlib import Path
from typing import Optional

import typer

from . import interrupts
from .errors import JamstressError, fail

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Protocol-controlled DEM compression of frictional disks and their stress correlations.")
import_app = typer.Typer(no_args_is_help=True, help="Bring packings in: LAMMPS files, PeGS .mat, CSV/HDF5 experiments.")
export_app = typer.Typer(no_args_is_help=True, help="Write packings for other codes.")
app.add_typer(import_app, name="import")
app.add_typer(export_app, name="export")
photoelastic_app = typer.Typer(no_args_is_help=True, help="Photoelastic images: render packings, solve images for forces.")
app.add_typer(photoelastic_app, name="photoelastic")


# the damping family's options, the same in every command that builds a model (docs/damping.md)
DAMPING_OPTION = typer.Option(None, help="viscoelastic (gran/hertz/history, the default) | coeff_restitution "
                              "(pair granular; needs --restitution); docs/damping.md")
RESTITUTION_OPTION = typer.Option(None, help="coefficient of restitution e of damping coeff_restitution")


def user_errors(fn):
    """Turn a JamstressError into ``error: <one line>`` on stderr and exit status 2 (no traceback);
    print warnings as ``warning: <message>`` lines."""

    @wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            with warnings.catch_warnings():
                warnings.showwarning = lambda message, *_, **__: typer.echo(f"warning: {message}", err=True)
                return fn(*args, **kwargs)
        except JamstressError as exc:
            typer.echo(f"error: {exc}", err=True)
            raise typer.Exit(2) from None
        except interrupts.Interrupted as exc:
            saved = f"checkpoint {exc.checkpoint}" if exc.checkpoint is not None else exc.detail
            resume = _command_line()
            if fn.__name__ in ("compress", "shear") and "--resume" not in sys.argv:
                resume += " --resume"
            typer.echo(f"interrupted by {exc.name}: {saved}; resume with: {resume}", err=True)
            raise typer.Exit(exc.exit_status) from None

    return wrapper


class CompressProgress:
    """Live line: cycle, cycle rate, φ, P vs target, phase and a rough ETA (rich)."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.recent = deque(maxlen=200)
        self.last_draw = 0.0
        self.live = None

    def __enter__(self):
        if not self.quiet:
            from rich.console import Console
            from rich.live import Live

            self.live = Live("starting…", console=Console(stderr=True), refresh_per_second=4, transient=False)
            self.live.__enter__()
        return self

    def __exit__(self, *exc):
        if self.live is not None:
            self.live.__exit__(*exc)

    def eta(self, row) -> str:
        """Seconds to the target: from the recent growth of ln P after jamming, from φ before (rough)."""
        if len(self.recent) < 2:
            return "?"
        (t0, c0, p0), (t1, c1, p1) = self.recent[0], self.recent[-1]
        if c1 == c0:
            return "?"
        per_cycle = (t1 - t0) / (c1 - c0)
        target = row["target_pressure"]
        if row["jammed"] and p0 > 0 and p1 > p0:
            cycles = math.log(target / p1) / ((math.log(p1) - math.log(p0)) / (c1 - c0))
        else:
            # to an assumed jamming point φ ≈ 0.84, then about 300 cycles to the target
            cycles = max(0.0, math.log(0.84 / row["packing_fraction"]) / (2 * row["strain_step"])) + 300
        seconds = max(0.0, cycles * per_cycle)
        return time.strftime("%H:%M:%S", time.gmtime(seconds)) if seconds < 86400 else f"{seconds / 86400:.1f} d"

    def _redraw(self, row: dict) -> bool:
        """Remember the row; True when the line is to be drawn again (4 times a second at most)."""
        now = time.perf_counter()
        self.recent.append((now, row["cycle"], row["pressure"]))
        if self.live is None or now - self.last_draw < 0.25:
            return False
        self.last_draw = now
        return True

    def __call__(self, row: dict) -> None:
        if not self._redraw(row):
            return
        rate = 0.0
        if len(self.recent) > 1 and self.recent[-1][0] > self.recent[0][0]:
            rate = (self.recent[-1][1] - self.recent[0][1]) / (self.recent[-1][0] - self.recent[0][0])
        state = "jammed" if row["jammed"] else "gas"  # shown in parentheses: brackets are rich markup
        self.live.update(f"cycle {row['cycle']}  {rate:.0f} cycles/s  φ = {row['packing_fraction']:.4f}  "
                         f"P = {row['pressure']:.4g} / {row['target_pressure']:g}  Z = {row['z']:.2f}  ({state})  "
                         f"relax {row['md_steps']} steps  ETA {self.eta(row)}")


@app.command()
@user_errors
def compress(
    out: Path = typer.Option(Path("packing.h5"), "--out", "-o", help="output packing file (HDF5)"),
    n: Optional[int] = typer.Option(None, help="number of disks [2000]"),
    protocol: Optional[str] = typer.Option(None, help="frictional | frictionless-until-jamming | agitated"),
    seed: Optional[int] = typer.Option(None, help="seed of the random dilute start [1]"),
    packing_fraction: Optional[float] = typer.Option(None, "--phi0", help="packing fraction of the dilute start [0.3]"),
    walls: Optional[bool] = typer.Option(None, "--walls/--no-walls", help="inside four walls, the biaxial apparatus "
                                         "(LAMMPS fix wall/gran hertz/history; docs/shear.md) [periodic]"),
    target_pressure: Optional[float] = typer.Option(None, help="target pressure [72, paper]"),
    strain_step: Optional[float] = typer.Option(None, help="box strain per cycle [2e-5, paper]"),
    force_tol: Optional[float] = typer.Option(None, help="relaxation tolerance on every |F|, |τ| [1e-7, paper]"),
    mu: Optional[float] = typer.Option(None, help="friction coefficient [0.5]"),
    kn: Optional[float] = typer.Option(None, help="Hertz normal stiffness (LAMMPS Kn) [2e5]"),
    gamma_n: Optional[float] = typer.Option(None, help="normal damping (LAMMPS gamma_n) [5000; the calibrated "
                                            "model: 5e4 with --dt 1e-4, docs/calibration.md]"),
    damping: Optional[str] = DAMPING_OPTION,
    restitution: Optional[float] = RESTITUTION_OPTION,
    dt: Optional[float] = typer.Option(None, help="MD time step [2e-4]"),
    max_relax_steps: Optional[int] = typer.Option(None, help="cap on MD steps of one relaxation [2e6]"),
    viscous_damping: Optional[float] = typer.Option(None, help="velocity damping rate γ, v × e^(−γ dt) per step [0: pure NVE, paper]"),
    quench_until_jamming: Optional[bool] = typer.Option(None, "--quench-until-jamming", help="zero every v and ω after each relaxation until jamming [off: NVE, paper]"),
    config: Optional[Path] = typer.Option(None, help="TOML run file (tables packing, model, compress)"),
    checkpoint: Optional[Path] = typer.Option(None, help="checkpoint file [<out>.ckpt.h5]"),
    checkpoint_every: Optional[float] = typer.Option(None, help="seconds between checkpoints [300]"),
    resume: bool = typer.Option(False, help="continue from the checkpoint"),
    backend: str = typer.Option("numba", help="numba (this process) | lammps (LAMMPS on --ranks MPI ranks)"),
    ranks: int = typer.Option(1, help="MPI ranks of the lammps backend"),
    lever_arm: Optional[str] = typer.Option(None, help="seed | lammps | contact [seed]; the lammps backend: lammps"),
    quiet: bool = typer.Option(False, help="no live progress display"),
):
    """Prepare a jammed packing: random dilute start, compress/relax cycles to the target pressure."""
    from . import backends
    from .config import RunConfig, load_run_config
    from .errors import one_line
    from .protocols import compress as run_compress
    from .protocols import resume_compress

    overrides = {"packing": {k: v for k, v in dict(n=n, seed=seed, packing_fraction=packing_fraction,
                                                   walled=walls).items() if v is not None},
                 "model": {k: v for k, v in dict(mu=mu, kn=kn, gamma_n=gamma_n, lever_arm=lever_arm, damping=damping,
                                                 restitution=restitution).items() if v is not None},
                 "compress": {k: v for k, v in dict(protocol=protocol, target_pressure=target_pressure,
                                                    strain_step=strain_step, force_tol=force_tol, dt=dt,
                                                    max_relax_steps=max_relax_steps, viscous_damping=viscous_damping,
                                                    quench_until_jamming=quench_until_jamming).items() if v is not None}}
    if checkpoint_every is not None:
        overrides["checkpoint_interval"] = checkpoint_every
    if config is not None:
        cfg = load_run_config(config, overrides)
        if out == Path("packing.h5"):
            out = Path(cfg.out)
    else:
        from pydantic import ValidationError

        try:
            cfg = RunConfig(**overrides)
        except ValidationError as exc:
            raise one_line(exc) from None
    ckpt = checkpoint or Path(cfg.checkpoint or f"{out}.ckpt.h5")
    chosen = backends.get(backend)
    root = not chosen.supports("mpi_ranks") or backends.load(backend).world_rank() == 0  # rank 0 reports and saves
    with interrupts.deferred():  # the run stops at a safe point on SIGINT / SIGTERM (interrupts.py)
        with CompressProgress(quiet or not root) as progress:
            options = dict(checkpoint_interval=cfg.checkpoint_interval, progress=progress, backend=backend, ranks=ranks)
            if resume:
                result = resume_compress(ckpt, **options)
            else:
                result = run_compress(cfg.packing.build(), cfg.model.build(), checkpoint=ckpt, **options,
                                      **cfg.compress.model_dump())
        if not root:
            return
        result.save(out)
        ckpt.unlink(missing_ok=True)
        interrupts.consume()  # a signal that came after the last cycle: the work is done and saved
    _summary_line(out, result.summary)


class ShearProgress(CompressProgress):
    """Live line: cycle of cycles, strain, P, the deviatoric stress and the ETA from the cycle rate (rich)."""

    def __call__(self, row: dict) -> None:
        if not self._redraw(row):
            return
        (t0, c0, _), (t1, c1, _) = self.recent[0], self.recent[-1]
        eta = "?" if c1 == c0 else time.strftime("%H:%M:%S", time.gmtime((row["cycles"] - c1) * (t1 - t0) / (c1 - c0)))
        self.live.update(f"cycle {row['cycle']} / {row['cycles']}  strain {row['strain']:.4f} / {row['max_strain']:g}  "
                         f"P = {row['pressure']:.4g}  (σxx − σyy)/2 = {row['deviatoric_stress']:.4g}  Z = {row['z']:.2f}  "
                         f"relax {row['md_steps']} steps  ETA {eta}")


@app.command()
@user_errors
def shear(
    packing: Path = typer.Argument(..., help="relaxed packing file (HDF5; periodic, or walled: its walls shear "
                                   "it), e.g. a compress result"),
    out: Path = typer.Option(Path("sheared.h5"), "--out", "-o", help="output packing file (HDF5)"),
    max_strain: float = typer.Option(0.1, help="final strain γ = ln(L_x/L_x0)"),
    strain_step: float = typer.Option(1e-4, help="ε per cycle: L_x × (1 + ε), L_y / (1 + ε)"),
    force_tol: float = typer.Option(1e-7, help="relaxation tolerance on every |F|, |τ| [1e-7, paper]"),
    dt: Optional[float] = typer.Option(None, help="MD time step [the compression's, else 2e-4]"),
    max_relax_steps: int = typer.Option(2_000_000, help="cap on the MD steps of one relaxation"),
    hold_pressure: Optional[float] = typer.Option(None, help="hold P at this value by rescaling the area after each "
                                                  "cycle [constant area]"),
    pressure_tolerance: float = typer.Option(0.01, help="with --hold-pressure: |P − target| / target"),
    checkpoint: Optional[Path] = typer.Option(None, help="checkpoint file [<out>.ckpt.h5]"),
    checkpoint_every: float = typer.Option(300.0, help="seconds between checkpoints"),
    resume: bool = typer.Option(False, help="continue from the checkpoint"),
    model_file: Optional[Path] = typer.Option(None, "--model", help="TOML file whose [model] table (compress "
                                              "--config's) is the contact model [the packing's; needed for an "
                                              "imported frame, which holds none]"),
    quiet: bool = typer.Option(False, help="no live progress display"),
):
    """Shear a relaxed packing quasi-statically at constant area or pressure (docs/shear.md): x stretched, y
    compressed."""
    from .config import load_run_config
    from .h5 import load_metadata, load_model
    from .model import HertzMindlin
    from .packing import Packing
    from .shearing import Shearer, resume_shear, shear_settings_from

    ckpt = checkpoint or Path(f"{out}.ckpt.h5")
    with interrupts.deferred():
        with ShearProgress(quiet) as progress:
            if resume:
                result = resume_shear(ckpt, checkpoint_interval=checkpoint_every, progress=progress)
            else:
                if not packing.exists():
                    raise fail("packing", str(packing), "no such file")
                start = Packing.load(packing)
                if model_file is not None:
                    cfg = load_run_config(model_file)  # a missing or bad file: one line that names it
                    if "model" not in cfg.model_fields_set:
                        raise fail("model", str(model_file), "has no [model] table")
                    model = cfg.model.build().to_dict()
                else:
                    model = load_model(packing)
                if model is None:
                    raise fail("packing", str(packing), "holds no model: give one with --model run.toml ([model])")
                compressed = load_metadata(packing).get("settings", {})
                settings = shear_settings_from(max_strain=max_strain, strain_step=strain_step, force_tol=force_tol,
                                               dt=dt or compressed.get("dt", 2e-4), max_relax_steps=max_relax_steps,
                                               hold_pressure=hold_pressure, pressure_tolerance=pressure_tolerance)
                result = Shearer(start, HertzMindlin.from_dict(model), settings, checkpoint=ckpt,
                                 checkpoint_interval=checkpoint_every, progress=progress).run()
        result.save(out)
        ckpt.unlink(missing_ok=True)
        interrupts.consume()
    s = result.summary
    typer.echo(f"{out}: {s['n_particles']} disks sheared to strain {s['strain']:.4f} in {s['cycles']} cycles, "
               f"P = {s['pressure']:.4g}, (σxx − σyy)/2 = {s['deviatoric_stress']:.4g}, Z = {s['z']:.3f}, "
               f"{s['md_steps']} MD steps, {s['wall_time_s']:.1f} s")


scaling_app = typer.Typer(no_args_is_help=True, help="The scaling campaign (docs/scaling.md): run its cells, record "
                          "finished samples into the records file, write the report from the records alone.")
app.add_typer(scaling_app, name="scaling")
SCALING_OUT = typer.Option(Path("runs/scaling"), "--out", "-o", help="campaign directory (runs/<cell>/…)")
SCALING_RECORDS = typer.Option(None, help="records file to update [OUT/scaling.json]")
SCALING_COMMIT = typer.Option(False, help="git-commit records, report and figures after every recorded sample")


@scaling_app.command("run")
@user_errors
def scaling_run(
    out: Path = SCALING_OUT,
    records: Optional[Path] = SCALING_RECORDS,
    cell: Optional[str] = typer.Option(None, help="one cell (e.g. n400-r3e-4) [the whole plan]"),
    protocol: Optional[str] = typer.Option(None, help="one protocol of the cell [both]"),
    sample_range: Optional[str] = typer.Option(None, help="samples first:end of the cell [0:plan]"),
    samples: Optional[int] = typer.Option(None, help="samples per protocol of the cell [plan]"),
    workers: int = typer.Option(1, help="samples run at once"),
    commit: bool = SCALING_COMMIT,
    quiet: bool = typer.Option(False, help="no progress lines"),
):
    """Run (or resume) the plan or one cell; every finished sample is recorded, the report rewritten."""
    from .scaling import reproduce_scaling

    reproduce_scaling(out, records=records, cell=cell, protocol=protocol, sample_range=sample_range, samples=samples,
                      commit=_git_commit_paths if commit else None, quiet=quiet, overrides={"workers": workers})


@scaling_app.command("record")
@user_errors
def scaling_record(out: Path = SCALING_OUT, records: Optional[Path] = SCALING_RECORDS,
                   cell: Optional[str] = typer.Option(None, help="only this cell [every cell]"),
                   commit: bool = SCALING_COMMIT):
    """Record every finished, unrecorded sample of OUT into the records file, then write the report."""
    from .scaling import reproduce_scaling

    reproduce_scaling(out, records=records, cell=cell, record_only=True, commit=_git_commit_paths if commit else None,
                      quiet=True)


@scaling_app.command("rerecord")
@user_errors
def scaling_rerecord(out: Path = SCALING_OUT, records: Optional[Path] = SCALING_RECORDS,
                     cell: str = typer.Option(..., help="the cell"), protocol: str = typer.Option(..., help="its protocol"),
                     sample_range: str = typer.Option(..., help="samples first:end"), commit: bool = SCALING_COMMIT):
    """Run the given samples afresh into OUT (an empty directory) and replace their records."""
    from .scaling import reproduce_scaling

    reproduce_scaling(out, records=records, cell=cell, protocol=protocol, sample_range=sample_range,
                      rerecord_samples=True, commit=_git_commit_paths if commit else None, quiet=True)


@scaling_app.command("report")
@user_errors
def scaling_report(records: Path = typer.Option(Path("docs/scaling.json"), help="the records file")):
    """Write the report (next to the records: scaling.md and figures/) from the records alone."""
    from .scaling import write_report

    if not records.exists():
        raise fail("records", str(records), "no such records file")
    typer.echo(write_report(records))


def _summary_line(out: Path, s: dict) -> None:
    jam = s["jamming"].get("packing_fraction")
    typer.echo(f"{out}: {s['protocol']} φ = {s['packing_fraction']:.4f} P = {s['pressure']:.4g} Z = {s['z']:.3f} "
               f"(non-rattlers {s['z_mechanical']:.3f}) φ_J = {jam if jam is None else round(jam, 4)} "
               f"cycles {s['cycles']} MD steps {s['md_steps']} in {s['wall_time_s']:.1f} s")


class EnsembleProgress:
    """Live lines (rich): samples done / total with an ETA, and cycle, φ, P of each running sample."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.live = None
        self.started = time.perf_counter()

    def __enter__(self):
        if not self.quiet:
            from rich.console import Console
            from rich.live import Live

            self.live = Live("starting workers…", console=Console(stderr=True), refresh_per_second=2)
            self.live.__enter__()
        return self

    def __exit__(self, *exc):
        if self.live is not None:
            self.live.__exit__(*exc)

    def __call__(self, state: dict) -> None:
        if self.live is None:
            return
        eta = state["eta_s"]
        eta_text = "?" if eta is None else time.strftime("%H:%M:%S", time.gmtime(eta)) if eta < 86400 else f"{eta / 86400:.1f} d"
        if eta is not None and state["eta_is_lower_bound"]:
            eta_text = f"≥ {eta_text} (a sample runs past the typical time)"
        lines = [f"samples {state['done']}/{state['total']} done, {state['failed']} failed, {state['queued']} queued  "
                 f"elapsed {time.strftime('%H:%M:%S', time.gmtime(time.perf_counter() - self.started))}  ETA {eta_text}"]
        for r in state["running"]:
            if "cycle" in r:
                lines.append(f"  {r['key']}: cycle {r['cycle']}  φ = {r['packing_fraction']:.4f}  "
                             f"P = {r['pressure']:.3g} / {r['target_pressure']:g}  ({'jammed' if r['jammed'] else 'gas'})")
            else:
                lines.append(f"  {r['key']}: starting")
        self.live.update("\n".join(lines))


def _git_commit_paths(paths: list, message: str, retries: int = 10) -> None:
    """``git add`` + ``git commit -- paths`` in the repository of the first path (only these files are committed;
    other staged changes stay staged); retried while another git holds the index lock. The scaling campaign's
    ``--commit``: committing is this CLI step's, never the library's."""
    import subprocess

    names = [str(Path(p).resolve()) for p in paths]
    repo = str(Path(names[0]).parent)
    for attempt in range(retries):
        add = subprocess.run(["git", "-C", repo, "add", "--", *names], capture_output=True, text=True)
        if add.returncode == 0:
            done = subprocess.run(["git", "-C", repo, "commit", "-q", "-m", message, "--", *names],
                                  capture_output=True, text=True)
            if done.returncode == 0 or "nothing to commit" in done.stdout + done.stderr:
                return
            err = done.stderr
        else:
            err = add.stderr
        if "index.lock" not in err:
            raise JamstressError(f"git commit of {names[0]} failed: {err.strip()}")
        time.sleep(3.0 * (attempt + 1))
    raise JamstressError(f"git commit of {names[0]}: the index stayed locked")


def _command_line() -> str:
    import shlex

    return " ".join(["jamstress", *(shlex.quote(a) for a in sys.argv[1:])])


@app.command()
@user_errors
def ensemble(
    out: Path = typer.Option(Path("runs"), "--out", "-o", help="ensemble directory (manifest.json, samples)"),
    protocol: list[str] = typer.Option(["frictional"], help="protocol(s); repeat the option for several"),
    n: int = typer.Option(2000, help="number of disks per sample"),
    samples: int = typer.Option(16, help="samples per protocol"),
    master_seed: int = typer.Option(1, help="seed from which every sample's seed is derived"),
    packing_fraction: float = typer.Option(0.3, "--phi0", help="packing fraction of the dilute starts"),
    target_pressure: Optional[float] = typer.Option(None, help="target pressure [72, paper]"),
    strain_step: Optional[float] = typer.Option(None, help="box strain per cycle [2e-5, paper]"),
    force_tol: Optional[float] = typer.Option(None, help="relaxation tolerance [1e-7, paper]"),
    max_relax_steps: Optional[int] = typer.Option(None, help="cap on MD steps of one relaxation [2e6]"),
    settle: bool = typer.Option(True, help="settle the overshoot onto the target pressure"),
    viscous_damping: Optional[float] = typer.Option(None, help="velocity damping rate γ [0: pure NVE, paper]"),
    workers: Optional[int] = typer.Option(None, help="samples run at once [all cores]"),
    scheduler: Optional[str] = typer.Option(None, help="Dask: 'local' (LocalCluster) or tcp://host:port"),
    checkpoint_every: float = typer.Option(300.0, help="seconds between checkpoints of each sample"),
    backend: str = typer.Option("numba", help="numba (CPU workers) | cuda (all samples as one GPU batch)"),
    quiet: bool = typer.Option(False, help="no live progress display"),
):
    """Independent samples of one or more protocols, resumable (rerun the command to continue)."""
    from .ensemble import ensemble_spec, run_ensembles

    compress = {k: v for k, v in dict(target_pressure=target_pressure, strain_step=strain_step, force_tol=force_tol,
                                      max_relax_steps=max_relax_steps, settle=settle,
                                      viscous_damping=viscous_damping).items() if v is not None}
    specs = [ensemble_spec(samples=samples, master_seed=master_seed, checkpoint_interval=checkpoint_every,
                           packing={"n": n, "packing_fraction": packing_fraction},
                           compress={"protocol": p, **compress}) for p in protocol]
    with EnsembleProgress(quiet) as progress:
        manifest = run_ensembles(specs, out, workers=workers, scheduler=scheduler, progress=progress, backend=backend)
    for spec in specs:
        rows = [s["summary"] for s in manifest.samples(spec.protocol, "done")]
        phi = sum(r["packing_fraction"] for r in rows) / len(rows)
        relaxed = sum(1 for r in rows if r.get("relaxed"))
        typer.echo(f"{out}/{spec.protocol}: {len(rows)} samples ({relaxed} relaxed to force_tol), mean φ = {phi:.4f}")


@app.command()
@user_errors
def reproduce(
    out: Path = typer.Option(Path("report"), "--out", "-o", help="report directory (runs/, analysis/, index.html)"),
    preset: str = typer.Option("quick", help="quick (≤ 20 min on 2 cores) | paper (N = 16000, long); the scaling "
                               "campaign is `jamstress scaling run`"),
    samples: Optional[int] = typer.Option(None, help="samples per protocol [preset]"),
    n: Optional[int] = typer.Option(None, help="disks per sample [preset]"),
    mu: Optional[float] = typer.Option(None, help="friction coefficient μ [preset]"),
    kn: Optional[float] = typer.Option(None, help="Hertz normal stiffness (LAMMPS Kn) [preset]"),
    gamma_n: Optional[float] = typer.Option(None, help="normal damping (LAMMPS gamma_n) [preset]"),
    damping: Optional[str] = DAMPING_OPTION,
    restitution: Optional[float] = RESTITUTION_OPTION,
    dt: Optional[float] = typer.Option(None, help="MD time step [preset]"),
    master_seed: int = typer.Option(1, help="seed from which every sample's seed is derived"),
    workers: Optional[int] = typer.Option(None, help="samples run at once [all cores]"),
    scheduler: Optional[str] = typer.Option(None, help="Dask: 'local' (LocalCluster) or tcp://host:port"),
    backend: str = typer.Option("numba", help="numba (CPU workers) | cuda (all samples as one GPU batch; "
                                "preset paper)"),
    quiet: bool = typer.Option(False, help="no live progress display"),
):
    """The paper's result in one command: both protocols, analysis, figures 1–6 and a report."""
    from .reproduce import PRESETS, preset_parameters, specs_from
    from .reproduce import reproduce as run

    if preset == "scaling":
        raise fail("preset", preset, "the scaling campaign is `jamstress scaling run` (docs/scaling.md)")
    if preset not in PRESETS:
        raise fail("preset", preset, f"expected one of {', '.join(PRESETS)} (the scaling campaign: jamstress "
                   "scaling run)")
    # every value checked before any work or output (a bad one is a one-line error)
    from . import backends

    backends.get(backend)
    specs_from(preset_parameters(preset, samples=samples, n=n, mu=mu, kn=kn, gamma_n=gamma_n, damping=damping,
                                 restitution=restitution, dt=dt), master_seed)
    with EnsembleProgress(quiet) as progress:
        results = run(out, preset, master_seed=master_seed, workers=workers, scheduler=scheduler, backend=backend,
                      command=_command_line(), progress=progress, samples=samples, n=n, mu=mu, kn=kn,
                      gamma_n=gamma_n, damping=damping, restitution=restitution, dt=dt)
    typer.echo(f"{out / 'index.html'}")
    for verdict in results["verdicts"]:
        typer.echo(verdict)


@app.command()
@user_errors
def analyze(inputs: list[Path] = typer.Argument(..., help="packing files (one ensemble)"),
            out: Path = typer.Option(Path("analysis.h5"), "--out", "-o", help="analysis file (HDF5)"),
            n_max: int = typer.Option(64, help="Fourier grid |n_x|, |n_y| <= n_max"),
            n_bins: int = typer.Option(16, help="log bins in |k|"),
            tol: float = typer.Option(1e-10, help="NUFFT tolerance"),
            margin: Optional[float] = typer.Option(None, help="walled frames: distance kept from the walls")):
    """S_P(k), S_τ(k) (also by direction, in sectors), V_P(R), V_τ(R), exponents ν, η, the window sums' growth and
    theory checks of an ensemble of packings."""
    from .analysis import analyze as run, load_analysis

    path = run([str(p) for p in inputs], out, n_max=n_max, n_bins=n_bins, tol=tol, margin=margin)
    ex = load_analysis(path)["exponents"]
    typer.echo(f"{path}: ν = {ex['nu']:.3g} ± {ex['nu_err']:.2g}, η = {ex['eta']:.3g} ± {ex['eta_err']:.2g}, "
               f"window sums V_P,sum ∝ R^{ex['pressure_sum_growth']:.3g}, V_τ,sum ∝ R^{ex['torque_sum_growth']:.3g} "
               f"(± {ex['torque_sum_growth_err']:.2g})")


@app.command()
@user_errors
def plot(analysis_file: Path, out: Path = typer.Option(Path("figures"), "--out", "-o", help="figure directory")):
    """Figures (PNG and PDF) of an analysis file: S_P, S_τ, V_P with guide lines, force chains."""
    from .analysis import plot as run

    out.mkdir(parents=True, exist_ok=True)
    for path in run(analysis_file, out):
        typer.echo(path)


@import_app.command("lammps")
@user_errors
def import_lammps(
    out: Path = typer.Option(..., "--out", "-o", help="output packing file (HDF5)"),
    data: Optional[Path] = typer.Option(None, help="LAMMPS data file (atom_style sphere)"),
    dump: Optional[Path] = typer.Option(None, help="dump custom per-atom file"),
    pairs: Optional[Path] = typer.Option(None, help="dump local file of compute property/local + pair/local"),
    frame: int = typer.Option(-1, help="frame index in the dump (-1: last)"),
    history: Optional[Path] = typer.Option(None, help="spring history file written by jamstress export"),
):
    """Import LAMMPS/LIGGGHTS output as a packing."""
    from .io.commands import import_lammps as run

    typer.echo(run(out, data=data, dump=dump, pairs=pairs, frame=frame, history=history))


@import_app.command("pegs")
@user_errors
def import_pegs(mat_file: Path, out: Path = typer.Option(..., "--out", "-o"),
                pixels_per_unit: Optional[float] = typer.Option(None, help="pixels per length unit [small diameter]")):
    """Import a PeGS solved .mat file (particle struct) as a walled packing."""
    from .io.commands import import_pegs as run

    typer.echo(run(mat_file, out, pixels_per_unit=pixels_per_unit))


@import_app.command("csv")
@user_errors
def import_csv(particles: Path, contacts: Optional[Path] = typer.Argument(None), out: Path = typer.Option(..., "--out", "-o"),
               length_scale: Optional[float] = typer.Option(None, help="file length units per small diameter")):
    """Import an experimental packing in the CSV (or HDF5) schema of docs/experimental_schema.md."""
    from .io.commands import import_csv as run

    typer.echo(run(particles, out, contacts=contacts, length_scale=length_scale))


@export_app.command("lammps")
@user_errors
def export_lammps(packing_file: Path, out: Path = typer.Option(..., "--out", "-o"),
                  dt: Optional[float] = typer.Option(None, help="also write an input snippet with this time step"),
                  history: Optional[Path] = typer.Option(None, help="also write the spring history (HDF5)")):
    """Write a LAMMPS data file (and input snippet, spring history) from a packing."""
    from .io.commands import export_lammps as run

    typer.echo(run(packing_file, out, dt=dt, history=history))


@photoelastic_app.command("render")
@user_errors
def photoelastic_render(packing_file: Path, out: Path = typer.Option(..., "--out", "-o", help="image file (PNG/TIFF)"),
                        ppu: float = typer.Option(..., help="pixels per length unit"),
                        f_sigma: float = typer.Option(..., help="stress-fringe value (force per length)"),
                        psf: float = typer.Option(0.0, help="Gaussian PSF sigma in pixels"),
                        noise: float = typer.Option(0.0, help="std of additive Gaussian noise"),
                        seed: int = typer.Option(0, help="noise seed"),
                        bright_field: bool = typer.Option(False, help="bright field (cos²) instead of dark field"),
                        supersample: int = typer.Option(1, help="samples per pixel side"),
                        bits: int = typer.Option(16, help="8 or 16 bits per pixel")):
    """The dark-field polariscope image of a packing (docs/photoelastic.md)."""
    from .photoelastic.commands import render_command

    typer.echo(render_command(packing_file, out, ppu=ppu, f_sigma=f_sigma, psf=psf, noise=noise, seed=seed,
                              bright_field=bright_field, supersample=supersample, bits=bits))


@photoelastic_app.command("solve")
@user_errors
def photoelastic_solve(image: Path, out: Path = typer.Option(..., "--out", "-o", help="solved packing (HDF5)"),
                       f_sigma: float = typer.Option(..., help="stress-fringe value (force per length)"),
                       packing: Optional[Path] = typer.Option(None, help="known geometry (packing HDF5)"),
                       normal: Optional[Path] = typer.Option(None, help="unpolarised image: detect the disks"),
                       ppu: Optional[float] = typer.Option(None, help="pixels per length unit (with --packing)"),
                       channel: Optional[int] = typer.Option(None, help="colour channel of the fringe image"),
                       normal_channel: Optional[int] = typer.Option(None, help="colour channel of the normal image"),
                       radii: Optional[str] = typer.Option(None, help="detection: min,max disk radius in pixels"),
                       psf: float = typer.Option(0.0, help="Gaussian PSF sigma in pixels (modelled)"),
                       bright_field: bool = typer.Option(False, help="the image is bright field"),
                       workers: int = typer.Option(1, help="processes"),
                       pixel_stride: int = typer.Option(1, help="fit every n-th pixel row and column"),
                       quiet: bool = typer.Option(False, help="no progress bar")):
    """Contact forces from a photoelastic image; the result feeds `jamstress analyze`."""
    from .photoelastic.commands import solve_command

    radii_px = None
    if radii is not None:
        try:
            radii_px = tuple(float(v) for v in radii.split(","))
            assert len(radii_px) == 2
        except (ValueError, AssertionError):
            raise JamstressError(f"radii = {radii!r}: expected min,max in pixels") from None
    typer.echo(solve_command(image, out, ppu=ppu, f_sigma=f_sigma, packing_file=packing, normal_file=normal,
                             channel=channel, normal_channel=normal_channel, psf=psf, bright_field=bright_field,
                             workers=workers, pixel_stride=pixel_stride, quiet=quiet, radii_px=radii_px))


def main() -> None:  # pragma: no cover - console entry point
    app(prog_name="jamstress")


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
