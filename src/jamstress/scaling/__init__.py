"""The scaling campaign (``jamstress scaling run|record|rerecord|report``): protocol convergence at N = 400 (Q1)
and the size ladder N = 1600 … 16000 (Q2), as resumable ensembles whose per-sample results are kept
as data (``docs/scaling.json``), so that every ensemble number can be recomputed without the packings.

A *cell* is one N and one protocol rung (strain step, relaxation cap, force tolerance), run for both
protocols with the same master seed (sample i of both starts from the same dilute packing). Cells
(``CELLS``) and the order and sample counts in which the campaign runs them (``PLAN``) are fixed
here; ``run_campaign`` runs them one after another on the ensemble machinery
(``jamstress.ensemble``: manifest, checkpoints, resumable samples), one ensemble directory per cell
under ``runs/<cell>``; processes may run different cells (``--cell``) into the same ``out`` and records file at
once (``records_lock``). ``record`` reads every finished sample file of a cell and writes its record
(one entry per cell and protocol) into the records file, atomically:

- per entry: protocol, N, the model, the compress settings (strain step, relaxation cap, force
  tolerance, dt …), the dilute start, master seed, the exact command, and the analysis parameters
  that make per-sample contributions additive: fixed log k-bin edges and radii per N (from the
  disks' area at φ 0.78 / 0.87, not from the samples), n_max, tol, ν and η fit ranges;
- per sample: index, seed, φ, φ_J, P, Z, Z (non-rattlers), MD steps, cycles, wall time, relaxed
  flag, the jamstress git commit that produced it, its S_P shell mean, mode count and mean |k|
  per k-bin (``sp``), and its within-sample variance of the circle-averaged pressure per radius
  together with its box pressure (``vp``: V_P's contribution is within + (P_s − ⟨P⟩)²);
- ``ensemble``: computed from the sample records alone by ``ensemble_from_records`` (S_P and V_P
  with errors over samples, S_P/⟨P⟩², ν and η with jackknife errors over samples when there are
  ≥ 3, means ± standard errors of φ, φ_J, Z, P, MD steps).

Analysis conventions are those of ``jamstress.analysis.analyze`` (16 log bins, n_max 64, tol
1e-10, Fourier V_P, ν over k ≤ 2π/(4 d̄), η over 2 d̄ ≤ R ≤ L/4), except that bin edges and radii are
fixed per N instead of taken from the ensemble's boxes. ``write_report`` turns the records alone
into ``scaling.md`` and the two figures.

Modules, each on the ones before it: ``plan`` (constants, cells, specs, commands, analysis parameters),
``statistics`` (ensemble numbers from records), ``records`` (per-sample records, the records file and its
lock, ``record``), ``report`` (``write_report``, figures, verdicts), ``runner`` (``run_campaign``,
``reproduce_scaling``, recording with a caller's ``commit`` hook: the library runs no git).
"""

from .plan import (RECORDS_VERSION, Committer, PROTOCOL_NAMES, MASTER_SEED, START_PACKING_FRACTION,
                   JACKKNIFE_MIN_SAMPLES, MODEL, DT, RUNGS, Q2_RUNG, CELLS, PLAN, ANALYSIS, RADII, cell_command,
                   cell_specs, analysis_parameters)
from .statistics import ensemble_from_records, leave_one_out_exponents
from .records import (sample_contributions, sample_record, summary_numbers, load_records, save_records, records_lock,
                      entry_key, record, recorded_samples, recorded_wall_time)
from .report import (Q1_RADII, Q1_QUANTITIES, PAPER_CONTRAST, SHORT, q1_values, difference_sigma, q1_comparison,
                     ladder, write_figures, running_samples, write_report, protocol_differences,
                     paired_difference_errors, published_gaps, q1_verdict, q1_equivalent_rung, q2_protocol_statement,
                     GREEK, Q2_COMPARABLE_N, q2_trends, q2_verdict)
from .runner import record_and_commit, parse_range, run_campaign, rerecord, reproduce_scaling

__all__ = ["RECORDS_VERSION", "Committer", "PROTOCOL_NAMES", "MASTER_SEED", "START_PACKING_FRACTION",
           "JACKKNIFE_MIN_SAMPLES", "MODEL", "DT", "RUNGS", "Q2_RUNG", "CELLS", "PLAN", "ANALYSIS", "RADII",
           "cell_command", "cell_specs", "analysis_parameters", "ensemble_from_records", "leave_one_out_exponents",
           "sample_contributions", "sample_record", "summary_numbers", "load_records", "save_records",
           "records_lock", "entry_key", "record", "recorded_samples", "recorded_wall_time", "Q1_RADII",
           "Q1_QUANTITIES", "PAPER_CONTRAST", "SHORT", "q1_values", "difference_sigma", "q1_comparison", "ladder",
           "write_figures", "running_samples", "write_report", "protocol_differences", "paired_difference_errors",
           "published_gaps", "q1_verdict", "q1_equivalent_rung", "q2_protocol_statement", "GREEK",
           "Q2_COMPARABLE_N", "q2_trends", "q2_verdict", "record_and_commit", "parse_range", "run_campaign",
           "rerecord", "reproduce_scaling"]
