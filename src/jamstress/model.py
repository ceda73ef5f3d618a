"""The contact model: ``HertzMindlin``, LAMMPS ``pair_style gran/hertz/history`` or ``pair_style granular``
with a restitution-based damping (DESIGN.md §2.2–2.3)."""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from .contact_law import DAMPING_RESTITUTION, DAMPING_VISCOELASTIC
from .errors import fail

LEVER_ARMS = ("seed", "lammps", "contact")
LEVER_ARM_CODE = {"seed": 0, "lammps": 1, "contact": 2}
# the damping families: "viscoelastic" is gran/hertz/history's (pair granular's ``damping viscoelastic``),
# "coeff_restitution" pair granular's ``damping coeff_restitution``. pair granular's ``damping tsuji`` (a
# polynomial fit of the same constant) is not offered: LAMMPS multiplied it by √2 after 2025.7.22 (measured:
# 2025.7.22 has no √2), so its meaning depends on the LAMMPS version
DAMPINGS = ("viscoelastic", "coeff_restitution")
# x_γt when not given: the ratio of gran/hertz/history's NULL, γ_t = ½ γ_n (LAMMPS itself has no default)
DEFAULT_X_GAMMA_T = 0.5
# √(3/2) and 2√(5/6) as LAMMPS writes them (gran_sub_mod_damping.cpp)
_ROOT_THREE_BY_TWO = 1.22474487139158894067
_TWO_ROOT_FIVE_BY_SIX = 1.82574185835055380345


@dataclass(frozen=True)
class HertzMindlin:
    """Hertz normal force + Mindlin tangential spring with history, Coulomb cap, damping.

    With ``damping="viscoelastic"`` (the default) the arguments mean exactly what LAMMPS'
    ``gran/hertz/history Kn Kt gamma_n gamma_t xmu dampflag`` mean: ``kt=None`` is LAMMPS' NULL
    (2/7 kn), ``gamma_t=None`` is NULL (½ gamma_n), ``tangential_damping=False`` is dampflag 0
    (gamma_t forced to 0). ``mu=0`` gives frictionless contacts.

    With ``damping="coeff_restitution"`` the model is LAMMPS' ``pair_style
    granular`` with ``hertz kn e damping coeff_restitution tangential mindlin kt x_gamma_t mu``
    (DESIGN.md §2.2b): the normal damping is set by the coefficient of restitution
    ``restitution`` = e, so a head-on collision rebounds with e at every impact speed;
    ``gamma_n`` is not used, ``gamma_t`` must stay None, and the tangential damping is
    ``x_gamma_t`` times the normal one (None: 0.5, as gran/hertz/history's NULL;
    ``tangential_damping=False``: 0). ``kt`` keeps its meaning (F_t = −k_t √(δR*) ξ − …).

    ``lever_arm`` selects the lever arms used for the slip velocity and the torque: "seed" (|r_ij|/2
    for both disks: angular momentum exact, the seed paper's τ_ij), "lammps" (R_i, R_j; the
    restitution family: R_i − δ/2 for the torque, as pair granular), "contact" (R_i − δ/2, R_j − δ/2,
    as LIGGGHTS).

    Defaults are documented choices (the paper's k_n, γ_n are in PRB 103, 054110, not known here):
    kn = 2e5, γ_n = 5000 (a strongly damped Hertz contact, fast quasi-static relaxation),
    μ = 0.5, lever arm "seed" (DESIGN.md §2.3).
    """

    kn: float = 2e5
    kt: float | None = None
    gamma_n: float = 5000.0
    gamma_t: float | None = None
    mu: float = 0.5
    tangential_damping: bool = True
    lever_arm: str = "seed"
    damping: str = "viscoelastic"
    restitution: float | None = None
    x_gamma_t: float | None = None

    def __post_init__(self):
        for name in ("kn", "gamma_n", "mu"):
            value = getattr(self, name)
            if not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(value) or value < 0:
                raise fail(name, value, "must be a finite number >= 0")
            object.__setattr__(self, name, float(value))
        if self.kn <= 0:
            raise fail("kn", self.kn, "the normal stiffness must be positive")
        for name in ("kt", "gamma_t"):
            value = getattr(self, name)
            if value is None:
                continue
            if not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(value) or value < 0:
                raise fail(name, value, "must be None (LAMMPS NULL) or a finite number >= 0")
            object.__setattr__(self, name, float(value))
        if self.mu > 10000.0:
            raise fail("mu", self.mu, "LAMMPS accepts 0 <= xmu <= 10000")
        if not isinstance(self.tangential_damping, (bool, np.bool_)):
            raise fail("tangential_damping", self.tangential_damping, "must be True or False (LAMMPS dampflag)")
        if self.lever_arm not in LEVER_ARMS:
            raise fail("lever_arm", self.lever_arm, f"expected one of {LEVER_ARMS}")
        if self.effective_kt == 0.0 and self.mu > 0:
            raise fail("kt", self.kt, "a frictional model (mu > 0) needs a positive tangential stiffness")
        self._check_damping()

    def _check_damping(self):
        if self.damping not in DAMPINGS:
            raise fail("damping", self.damping, f"expected one of {', '.join(DAMPINGS)}")
        if self.damping == "viscoelastic":
            for name in ("restitution", "x_gamma_t"):
                if getattr(self, name) is not None:
                    raise fail(name, getattr(self, name), 'only the restitution damping (damping="coeff_restitution") '
                               'uses it')
            return
        e = self.restitution
        if e is None or not isinstance(e, (int, float, np.floating, np.integer)) or not 0.0 < e <= 1.0:
            raise fail("restitution", e, f'damping="{self.damping}" needs a coefficient of restitution 0 < e <= 1')
        object.__setattr__(self, "restitution", float(e))
        if self.gamma_t is not None:
            raise fail("gamma_t", self.gamma_t, f'damping="{self.damping}" sets the tangential damping by x_gamma_t')
        x = self.x_gamma_t
        if x is not None:
            if not isinstance(x, (int, float, np.floating, np.integer)) or not math.isfinite(x) or x < 0:
                raise fail("x_gamma_t", x, "must be None or a finite number >= 0")
            object.__setattr__(self, "x_gamma_t", float(x))

    @property
    def effective_kt(self) -> float:
        """k_t as LAMMPS uses it: NULL → 2/7 k_n."""
        return self.kn * 2.0 / 7.0 if self.kt is None else self.kt

    @property
    def effective_gamma_t(self) -> float:
        """γ_t as LAMMPS uses it: NULL → ½ γ_n; dampflag 0 → 0."""
        if not self.tangential_damping:
            return 0.0
        return 0.5 * self.gamma_n if self.gamma_t is None else self.gamma_t

    @property
    def lever_arm_code(self) -> int:
        return LEVER_ARM_CODE[self.lever_arm]

    @property
    def effective_x_gamma_t(self) -> float:
        """x_γt as the restitution family uses it: None → 0.5; tangential_damping False → 0."""
        if not self.tangential_damping:
            return 0.0
        return DEFAULT_X_GAMMA_T if self.x_gamma_t is None else self.x_gamma_t

    @property
    def restitution_damping_constant(self) -> float:
        """β of pair granular's damping prefactor η = β √(m_eff F_ne/δ), from e as LAMMPS computes it
        for a Hertz contact: β = −√(3/2)·2√(5/6) ln e / √(π² + ln² e)."""
        if self.damping != "coeff_restitution":
            raise fail("damping", self.damping, "the viscoelastic family has no restitution constant")
        log_e = math.log(self.restitution)
        return -_ROOT_THREE_BY_TWO * _TWO_ROOT_FIVE_BY_SIX * log_e / math.sqrt(math.pi * math.pi + log_e * log_e)

    def kernel_damping(self) -> tuple[float, float, int]:
        """(damp_n, damp_t, family code) as the pair law takes them (``contact_law.hertz_mindlin_pair``)."""
        if self.damping == "viscoelastic":
            return self.gamma_n, self.effective_gamma_t, DAMPING_VISCOELASTIC
        return self.restitution_damping_constant, self.effective_x_gamma_t, DAMPING_RESTITUTION

    def with_mu(self, mu: float) -> "HertzMindlin":
        return replace(self, mu=mu)

    def lammps_pair_commands(self) -> list[str]:
        """The equivalent LAMMPS pair_style and pair_coeff commands (lever arm "lammps" reproduces them)."""
        if self.damping == "viscoelastic":
            kt = "NULL" if self.kt is None else repr(self.kt)
            gt = "NULL" if self.gamma_t is None else repr(self.gamma_t)
            return [f"pair_style gran/hertz/history {self.kn!r} {kt} {self.gamma_n!r} {gt} {self.mu!r} "
                    f"{int(bool(self.tangential_damping))}", "pair_coeff * *"]
        return ["pair_style granular",
                f"pair_coeff * * hertz {self.kn!r} {self.restitution!r} damping {self.damping} "
                f"tangential mindlin {self.effective_kt!r} {self.effective_x_gamma_t!r} {self.mu!r}"]

    def lammps_wall_commands(self, planes) -> list[str]:
        """LAMMPS ``fix wall/gran hertz/history`` commands of flat walls at x = planes[0], planes[1] and
        y = planes[2], planes[3] with this model's constants: what a walled ``Simulation`` computes with
        ``lever_arm="lammps"`` (under ``boundary f f p``; the viscoelastic family only)."""
        if self.damping != "viscoelastic":
            raise fail("damping", self.damping, "fix wall/gran hertz/history has the viscoelastic damping only")
        args = self.lammps_pair_commands()[0].split(maxsplit=2)[2]
        return [f"fix wall_{axis} all wall/gran hertz/history {args} {axis}plane {float(planes[2 * k])!r} "
                f"{float(planes[2 * k + 1])!r}" for k, axis in enumerate("xy")]

    def to_dict(self) -> dict:
        """The fields; the restitution family's three only where they are used (older files lack them)."""
        d = asdict(self)
        if self.damping == "viscoelastic":
            for name in ("damping", "restitution", "x_gamma_t"):
                del d[name]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "HertzMindlin":
        return cls(**{f.name: d[f.name] for f in fields(cls) if f.name in d})

    # ------------------------------------------------------------------ time step bound
    def critical_time_step(self, radii: np.ndarray, masses: np.ndarray, max_overlap: float) -> float:
        """Stability bound 2/ω_max of velocity Verlet for the stiffest contact (seconds in reduced units).

        ω_max² = k_eff/m_eff with the Hertz stiffness k_eff = dF/dδ = 1.5 k_n √(R* δ) at the
        stated largest overlap δ = ``max_overlap`` (absolute length), R* = R_i R_j/(R_i+R_j) of
        the two largest disks, m_eff of the two lightest; the damping rate γ_n √(R*δ) adds to it
        (critically damped bound: dt < 2/(ω + rate)).
        """
        r_star = 0.5 * float(np.max(radii))
        m_eff = 0.5 * float(np.min(masses))
        root = math.sqrt(r_star * max_overlap)
        omega = math.sqrt(1.5 * self.kn * root / m_eff)
        rate = self.gamma_n * root
        return 2.0 / (omega + rate)

    def check_time_step(self, dt: float, radii, masses, max_overlap_fraction: float = 0.1,
                        safety: float = 0.1) -> None:
        """Warn when dt exceeds ``safety`` × the Verlet bound at overlap ``max_overlap_fraction`` × smallest radius.

        The defaults (10% overlap of the small disk, a tenth of the bound, i.e. about 30 steps per
        contact oscillation) are a documented rule of thumb for DEM, not a LAMMPS value.
        """
        overlap = max_overlap_fraction * float(np.min(radii))
        bound = self.critical_time_step(radii, masses, overlap)
        if dt > safety * bound:
            warnings.warn(
                f"dt = {dt:g}: above {safety:g} x the Verlet stability bound {bound:.3g} for kn = {self.kn:g} "
                f"at overlap {overlap:.3g} ({max_overlap_fraction:g} x smallest radius); results may be inaccurate "
                "or unstable", RuntimeWarning, stacklevel=3)
