"""Ensembles of independent compressions: seeds, a manifest, resumable samples, local pool or Dask.

An ensemble is ``samples`` runs of one protocol from random dilute starts. Sample ``i`` starts
from ``Packing.random(seed=sample_seed(master_seed, i))`` — the same start for every protocol,
so two protocols compared with one master seed are paired sample by sample — and its agitation
kicks (protocol "agitated") use the same seed.

Layout of an ensemble directory::

    manifest.json                  what exists: specs, and per sample seed, file, status, attempts, summary
    <protocol>/sample_007.h5       a finished sample (CompressionResult.save)
    <protocol>/sample_007.ckpt.h5  checkpoint of a running or interrupted sample (removed when done)
    <protocol>/sample_007.progress.json   last cycle, φ, P of a running sample (for the live display)
    <protocol>/sample_007.lock     held (flock) by the process running the sample

Only the driving process writes the manifest (atomically). A sample whose final file exists is
never recomputed; an interrupted one resumes from its checkpoint (bitwise as if never stopped);
a failed one is retried ``retries`` times, then marked "failed" and retried on the next run.
Workers are a local process pool (default: one process per core, one numba thread each) or a
Dask distributed cluster (``scheduler="local"`` starts a LocalCluster, or ``"tcp://host:port"``).
The same sample gives the same bits whichever executor ran it.
"""

from __future__ import annotations

import fcntl
import json
import os
import signal
import time
import warnings
from pathlib import Path
from typing import Callable

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from . import backends, interrupts
from ._version import __version__
from .config import ModelConfig, PackingConfig
from .errors import JamstressError, fail, one_line
from .h5 import load_metadata
from .provenance import git_commit
from .protocols import CompressSettings, Compressor, check_settings_on

MANIFEST = "manifest.json"
MANIFEST_VERSION = 1


def sample_seed(master_seed: int, index: int) -> int:
    """Seed of sample ``index``: a 31-bit integer from numpy's SeedSequence(master_seed, spawn_key=(index,))."""
    state = np.random.SeedSequence(int(master_seed), spawn_key=(int(index),)).generate_state(1, np.uint32)[0]
    return int(state >> np.uint32(1))


class EnsembleSpec(BaseModel):
    """One protocol's ensemble: the dilute start, the model, the compress settings and how many samples."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    samples: int = Field(16, gt=0)
    master_seed: int = Field(1, ge=0)
    packing: PackingConfig = PackingConfig()
    model: ModelConfig = ModelConfig()
    compress: CompressSettings = CompressSettings()
    threads: int = Field(1, gt=0, description="numba threads per sample")
    checkpoint_interval: float = Field(300.0, gt=0, description="seconds between checkpoints of a sample")

    @property
    def protocol(self) -> str:
        return self.compress.protocol

    def same_runs(self) -> dict:
        """Everything that determines a sample's result (not the sample count, threads or checkpoint interval)."""
        d = self.model_dump(mode="json", exclude={"samples", "threads", "checkpoint_interval"})
        d["packing"].pop("seed")
        d["compress"].pop("seed")
        return d


def ensemble_spec(**kwargs) -> EnsembleSpec:
    """Validate an ensemble spec; a bad value is a one-line JamstressError naming the key."""
    try:
        return EnsembleSpec(**kwargs)
    except ValidationError as exc:
        raise one_line(exc) from None


def sample_key(protocol: str, index: int) -> str:
    return f"{protocol}/{index:03d}"


def sample_paths(outdir: Path, protocol: str, index: int) -> dict:
    stem = Path(outdir) / protocol / f"sample_{index:03d}"
    return {"file": stem.with_suffix(".h5"), "checkpoint": Path(f"{stem}.ckpt.h5"),
            "progress": Path(f"{stem}.progress.json"), "lock": Path(f"{stem}.lock")}


def _write_json_atomic(path: Path, data: dict) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(data, indent=1, default=str))
    os.replace(tmp, path)


# ---------------------------------------------------------------------------- one sample (in a worker)
def run_sample(task: dict) -> dict:
    """Run (or resume, or just read back) one sample; returns its compression summary. Picklable for any pool.
    Warnings raised while it runs are returned in the summary's ``warnings`` (messages) for the driver.

    task: {"spec": EnsembleSpec as dict, "index": int, "outdir": str[, "backend": a backend name, default "numba"]}.
    """
    spec = EnsembleSpec.model_validate(task["spec"])
    index = int(task["index"])
    paths = sample_paths(Path(task["outdir"]), spec.protocol, index)
    paths["file"].parent.mkdir(parents=True, exist_ok=True)
    with open(paths["lock"], "w") as lock:
        # one process per sample: a worker orphaned by a killed driver finishes before a rerun's starts
        fcntl.flock(lock, fcntl.LOCK_EX)
        if paths["file"].exists():
            return load_metadata(paths["file"])["compression"]
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            summary = _compress_sample(spec, index, paths, task.get("backend", "numba"))
        messages = list(dict.fromkeys(str(w.message) for w in caught))
        return {**summary, "warnings": messages} if messages else summary


def _compress_sample(spec: EnsembleSpec, index: int, paths: dict, backend: str) -> dict:
    last = [0.0]

    def progress(row):
        now = time.time()
        if now - last[0] >= 2.0:
            last[0] = now
            _write_json_atomic(paths["progress"], {k: row[k] for k in (
                "cycle", "packing_fraction", "pressure", "target_pressure", "jammed", "elapsed", "phase",
                "strain_step")})

    if paths["checkpoint"].exists():
        runner = Compressor.resume(paths["checkpoint"], checkpoint_interval=spec.checkpoint_interval,
                                   progress=progress, threads=spec.threads, backend=backend)
    else:
        packing, settings = sample_start(spec, index)
        runner = Compressor(packing, spec.model.build(), settings, checkpoint=paths["checkpoint"],
                            checkpoint_interval=spec.checkpoint_interval, progress=progress, threads=spec.threads,
                            backend=backend)
    return save_sample(runner.run(), spec, index, paths)


def sample_start(spec: EnsembleSpec, index: int):
    """(dilute start, compress settings) of sample ``index``."""
    seed = sample_seed(spec.master_seed, index)
    packing = spec.packing.build(seed)
    return packing, spec.compress.model_copy(update={"seed": seed})


def save_sample(result, spec: EnsembleSpec, index: int, paths: dict) -> dict:
    """Write sample ``index``'s CompressionResult to ``paths["file"]`` with its ensemble metadata (protocol,
    index, seeds, commit), creating its folder, and remove its checkpoint and progress files; returns the
    compression summary."""
    result.packing = result.packing.replace(metadata={**result.packing.metadata, "ensemble": {
        "protocol": spec.protocol, "index": index, "seed": sample_seed(spec.master_seed, index),
        "master_seed": spec.master_seed, "git_commit": git_commit()}})
    paths["file"].parent.mkdir(parents=True, exist_ok=True)
    result.save(paths["file"])
    paths["checkpoint"].unlink(missing_ok=True)
    paths["progress"].unlink(missing_ok=True)
    return result.summary


def _run_as_batch(backend: str, todo: list, by_protocol: dict, outdir: Path, manifest: "Manifest") -> None:
    """Every pending sample as one batch of a batching backend (its ``compress_batch``); no checkpoints there."""
    specs = [by_protocol[e["protocol"]] for e in todo]
    starts = [sample_start(spec, e["index"]) for spec, e in zip(specs, todo)]
    compress_batch = backends.load(backend).compress_batch
    results = compress_batch([p for p, _ in starts], [spec.model.build() for spec in specs], [s for _, s in starts])
    for entry, spec, result in zip(todo, specs, results):
        paths = sample_paths(outdir, spec.protocol, entry["index"])
        entry.update(status="done", summary=save_sample(result, spec, entry["index"], paths))
        entry["attempts"] += 1
    manifest.save()


# ---------------------------------------------------------------------------- the driver
def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for key, value in d.items():
        if isinstance(value, dict):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


class Manifest:
    """``manifest.json`` of an ensemble directory; only the driver writes it, atomically."""

    def __init__(self, outdir: Path):
        self.outdir = Path(outdir)
        self.path = self.outdir / MANIFEST
        if self.path.exists():
            try:
                self.data = json.loads(self.path.read_text())
            except json.JSONDecodeError as exc:
                raise JamstressError(f"{self.path}: not valid JSON ({exc})") from None
            if self.data.get("version") != MANIFEST_VERSION:
                raise fail(f"{self.path}: version", self.data.get("version"), f"expected {MANIFEST_VERSION}")
        else:
            self.data = {"version": MANIFEST_VERSION, "jamstress_version": __version__, "ensembles": {},
                         "samples": {}}

    def add(self, spec: EnsembleSpec) -> None:
        """Register an ensemble; an existing one must describe the same runs (more samples are fine)."""
        old = self.data["ensembles"].get(spec.protocol)
        if old is not None:
            before = _flatten(EnsembleSpec.model_validate(old).same_runs())
            for name, value in _flatten(spec.same_runs()).items():
                if before.get(name) != value:
                    raise fail(name, value, f"{self.path} holds {spec.protocol} samples made with "
                                            f"{before.get(name)}; use another output directory")
        self.data["ensembles"][spec.protocol] = spec.model_dump(mode="json")
        for i in range(spec.samples):
            key = sample_key(spec.protocol, i)
            files = sample_paths(self.outdir, spec.protocol, i)
            entry = self.data["samples"].setdefault(key, {
                "protocol": spec.protocol, "index": i, "seed": sample_seed(spec.master_seed, i),
                "file": str(files["file"].relative_to(self.outdir)), "status": "pending", "attempts": 0})
            if entry["status"] == "done" and not files["file"].exists():
                entry["status"] = "pending"  # its file was removed: run it again
            if entry["status"] == "failed":
                entry["attempts"] = 0  # a new run retries failed samples

    def save(self) -> None:
        self.outdir.mkdir(parents=True, exist_ok=True)
        _write_json_atomic(self.path, self.data)

    def samples(self, protocol: str | None = None, status: str | None = None) -> list[dict]:
        return [s for s in self.data["samples"].values()
                if (protocol is None or s["protocol"] == protocol) and (status is None or s["status"] == status)]

    def files(self, protocol: str) -> list[Path]:
        """Finished sample files of one protocol, in sample order."""
        done = sorted(self.samples(protocol, "done"), key=lambda s: s["index"])
        return [self.outdir / s["file"] for s in done]


INTERRUPTED = "interrupted"  # pool.result's error for a sample stopped by a signal: pending again, no attempt used


def _outcome(future):
    """(summary, None) of a finished sample, or (None, INTERRUPTED) when a signal stopped it; other errors raise."""
    try:
        return future.result(), None
    except interrupts.Interrupted:
        return None, INTERRUPTED


def _worker_signals() -> None:
    """A local worker ignores SIGINT (the driver passes signals on as SIGTERM) and records SIGTERM while idle."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    interrupts.record_only((signal.SIGTERM,))


class _LocalPool:
    """concurrent.futures process pool (spawned workers), rebuilt if a worker dies."""

    def __init__(self, workers: int):
        self.workers = workers
        self._start()

    def _start(self):
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self.pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                        initializer=_worker_signals)

    def interrupt(self, futures) -> None:
        """Pass the driver's signal on to the workers as SIGTERM (their own SIGINT is ignored, so that a terminal's
        Ctrl-C, which reaches the whole process group, is acted on once, by the driver); each running sample
        writes its checkpoint and ends with ``Interrupted``."""
        for process in list(getattr(self.pool, "_processes", {}).values()):
            try:
                os.kill(process.pid, signal.SIGTERM)
            except (ProcessLookupError, AttributeError):
                pass

    def submit(self, task: dict, key: str):
        return self.pool.submit(run_sample, task)

    def wait_any(self, futures, timeout: float):
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(futures, timeout=timeout, return_when=FIRST_COMPLETED)
        return done

    def result(self, future):
        from concurrent.futures.process import BrokenProcessPool

        try:
            return _outcome(future)
        except BrokenProcessPool:
            self.pool.shutdown(wait=False, cancel_futures=True)
            self._start()
            return None, "a worker process died"
        except Exception as exc:  # noqa: BLE001 - reported in the manifest, retried
            return None, f"{type(exc).__name__}: {exc}"

    def close(self):
        self.pool.shutdown(wait=True, cancel_futures=True)


class _DaskPool:
    """dask.distributed client: ``"local"`` starts a LocalCluster of ``workers`` single-thread processes."""

    def __init__(self, scheduler: str, workers: int):
        try:
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise fail("scheduler", scheduler, "needs dask.distributed (pip install 'dask[distributed]')") from None
        self.cluster = None
        if scheduler == "local":
            self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                        dashboard_address=None, silence_logs=40)
            self.client = Client(self.cluster)
        else:
            try:
                self.client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as exc:
                raise fail("scheduler", scheduler, f"cannot connect ({exc})") from None

    def submit(self, task: dict, key: str):
        return self.client.submit(run_sample, task, key=f"jamstress-{key}-{time.time_ns()}", pure=False)

    def interrupt(self, futures) -> None:
        """Dask workers are not ours to signal: the running samples are cancelled and resume from their last
        periodic checkpoint."""
        self.client.cancel(list(futures))

    def wait_any(self, futures, timeout: float):
        from dask.distributed import wait
        from dask.distributed.client import FIRST_COMPLETED

        try:
            done, _ = wait(list(futures), timeout=timeout, return_when=FIRST_COMPLETED)
        except TimeoutError:
            return set()
        return done

    def result(self, future):
        try:
            return _outcome(future)
        except Exception as exc:  # noqa: BLE001 - reported in the manifest, retried
            if type(exc).__name__ == "CancelledError":
                return None, INTERRUPTED
            return None, f"{type(exc).__name__}: {exc}"

    def close(self):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def run_ensembles(specs: list[EnsembleSpec], outdir, *, workers: int | None = None, scheduler: str | None = None,
                  retries: int = 2, progress: Callable[[dict], None] | None = None, backend: str = "numba",
                  first: int = 0, skip: frozenset = frozenset(), typical_wall_s: float | None = None) -> Manifest:
    """Run (or resume) the ensembles ``specs`` into ``outdir``; returns the manifest.

    workers   : parallel samples (default: the machine's cores)
    scheduler : None (local process pool), "local" (Dask LocalCluster) or a Dask scheduler address
    retries   : attempts after a failure before a sample is marked "failed" (this run)
    progress  : called about once a second, and when a sample ends, with {"done", "total", "failed", "running":
                [...], "eta_s", "eta_is_lower_bound"}; "done" and "total" count the samples this call covers (``first`` on, not in
                ``skip``); the ETA is a lower bound while a running sample is past the typical wall time
    backend   : a name of ``jamstress.backends``: with the capability "batching" ("cuda") all pending samples
                run as one batch in this process; otherwise ("numba") in the workers, each sample
                checkpointed (the backend needs "bitwise_resume")
    first     : run only samples with index >= first (with ``spec.samples`` as the end: one range of samples)
    skip      : (protocol, index) pairs not to run (their results exist elsewhere, e.g. the scaling records)
    typical_wall_s : a sample's expected wall time (s), for the ETA until a sample of ``outdir`` has finished
                (e.g. from the records of earlier machines); afterwards the ETA uses this directory's own times
    Raises JamstressError (one line) at the end if any sample failed.
    """
    b = backends.get(backend)
    if not b.supports("batching"):
        b.require("bitwise_resume", "backend", backend)  # workers checkpoint and resume every sample
    for spec in specs:
        check_settings_on(backend, spec.compress, f"{spec.protocol}.compress")
        if spec.packing.walled:
            b.require("walls", f"{spec.protocol}.packing.walled", True)
    outdir = Path(outdir)
    if outdir.exists() and not outdir.is_dir():
        raise fail("out", str(outdir), "exists and is not a directory")
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 1:
        raise fail("workers", workers, "must be at least 1")
    if len({s.protocol for s in specs}) != len(specs):
        raise fail("specs", [s.protocol for s in specs], "one ensemble per protocol in one directory")
    manifest = Manifest(outdir)
    for spec in specs:
        manifest.add(spec)
    manifest.save()
    by_protocol = {s.protocol: s for s in specs}
    scope = [s for s in manifest.data["samples"].values()
             if s["protocol"] in by_protocol and first <= s["index"] < by_protocol[s["protocol"]].samples
             and (s["protocol"], s["index"]) not in skip]
    todo = [s for s in scope if s["status"] != "done"]
    todo.sort(key=lambda s: (s["index"], s["protocol"]))  # interleave protocols: partial results stay comparable
    if not todo:
        return manifest
    if b.supports("batching"):
        _run_as_batch(backend, todo, by_protocol, outdir, manifest)
        return manifest
    pool = _DaskPool(scheduler, workers) if scheduler else _LocalPool(workers)
    running: dict = {}  # future -> sample entry
    queue = list(todo)
    durations = [s["summary"]["wall_time_s"] for s in manifest.samples(status="done") if "summary" in s]
    prior = [] if typical_wall_s is None else [float(typical_wall_s)]
    warned: set = set()
    # SIGINT / SIGTERM (interrupts.py): no new sample; the running ones write their checkpoints and end
    with interrupts.deferred():
        try:
            _drive(pool, queue, running, manifest, by_protocol, outdir, backend, workers, retries, durations, prior,
                   warned, scope, progress)
        finally:
            pool.close()
            for entry in manifest.data["samples"].values():
                if entry["status"] == "running":
                    entry["status"] = "pending"
            manifest.save()
        stopping = interrupts.consume()
    if stopping is not None:
        raise interrupts.Interrupted(stopping, None, f"the running samples of {outdir} wrote their checkpoints")
    failed = manifest.samples(status="failed")
    if failed:
        worst = failed[0]
        raise JamstressError(f"{len(failed)} sample(s) failed after {retries + 1} attempts, e.g. "
                             f"{sample_key(worst['protocol'], worst['index'])}: {worst['errors'][-1]}; "
                             f"rerun the command to retry them")
    return manifest


def _drive(pool, queue, running, manifest, by_protocol, outdir, backend, workers, retries, durations, prior, warned,
           scope, progress) -> None:
    """Keep ``workers`` samples running until the queue is empty; on a pending signal submit nothing more and
    pass it on to the running samples, which checkpoint and end (their entries go back to pending)."""
    stopping = False
    reported = 0.0  # progress once a second and whenever a sample ends; signals are looked at four times a second
    while queue or running:
        if interrupts.pending() is not None and not stopping:
            stopping = True
            queue.clear()
            pool.interrupt(list(running))
        while queue and len(running) < workers:
            entry = queue.pop(0)
            task = {"spec": by_protocol[entry["protocol"]].model_dump(mode="json"), "index": entry["index"],
                    "outdir": str(outdir), "backend": backend}
            key = sample_key(entry["protocol"], entry["index"])
            running[pool.submit(task, key)] = entry
            entry["status"] = "running"
            manifest.save()
        finished = pool.wait_any(list(running), timeout=0.25)  # a signal is acted on within 0.25 s
        for future in finished:
            if future not in running:  # lost with a dead worker below
                continue
            entry = running.pop(future)
            summary, error = pool.result(future)
            if error == INTERRUPTED:
                entry["status"] = "pending"
                manifest.save()
                continue
            entry["attempts"] += 1
            if error is None:
                entry.update(status="done", summary=summary)
                durations.append(summary["wall_time_s"])
                _pass_on_warnings(summary, sample_key(entry["protocol"], entry["index"]), warned)
            else:
                entry.setdefault("errors", []).append(error)
                entry["status"] = "pending" if entry["attempts"] <= retries else "failed"
                if entry["status"] == "pending" and not stopping:
                    queue.insert(0, entry)
            manifest.save()
            if error == "a worker process died":  # the pool was rebuilt: every other running sample was lost too
                for other in list(running):
                    lost = running.pop(other)
                    lost["status"] = "pending"
                    if not stopping:
                        queue.insert(0, lost)
                manifest.save()
        if progress is not None and (finished or time.monotonic() - reported >= 1.0):
            reported = time.monotonic()
            progress(_progress_state(manifest, outdir, scope, running.values(), queue, durations or prior,
                                     workers))


def _pass_on_warnings(summary: dict, key: str, warned: set) -> None:
    """Re-raise a worker's warnings in the driver, each text once per run, naming the first sample."""
    for message in summary.get("warnings", []):
        if message not in warned:
            warned.add(message)
            warnings.warn(f"sample {key}: {message}", RuntimeWarning, stacklevel=3)


def _progress_state(manifest, outdir, scope, running, queue, durations, workers) -> dict:
    """The ``progress`` dict: ``scope`` (the manifest entries this run covers) gives "done" and "total";
    the ETA spreads the mean of ``durations`` over what is queued and what still runs. A running sample past
    that mean has an unknown remainder, counted as zero: the ETA is then a lower bound ("eta_is_lower_bound")."""
    live = []
    for entry in running:
        path = sample_paths(outdir, entry["protocol"], entry["index"])["progress"]
        try:
            row = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            row = {}
        live.append({"key": sample_key(entry["protocol"], entry["index"]), **row})
    done = sum(entry["status"] == "done" for entry in scope)
    eta, overdue = None, False
    if durations:
        mean = float(np.mean(durations))
        elapsed = [r.get("elapsed", 0.0) for r in live]
        remaining = len(queue) * mean + sum(max(0.0, mean - e) for e in elapsed)
        eta, overdue = remaining / max(1, workers), any(e > mean for e in elapsed)
    return {"done": done, "total": len(scope), "failed": len(manifest.samples(status="failed")), "running": live,
            "queued": len(queue), "eta_s": eta, "eta_is_lower_bound": overdue}
