"""The state of a 2D packing of disks, periodic (simulations) or walled (experiments): ``Packing``, its
``Contacts`` and ``WallContacts``.

Conventions (DESIGN.md §2.1): reduced units, box ``[0, Lx) x [0, Ly)``, masses ``ρπr²`` and
moments of inertia ``½ m r²`` for 2D disks (``convention="disk"``, LAMMPS ``set density/disc``
with ``fix nve/sphere disc``); ``convention="sphere"`` gives LAMMPS' 3D defaults
``ρ·4/3·πr³`` and ``0.4 m r²``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np

from . import h5
from .errors import JamstressError, fail
from .geometry import min_image
from .neighbors import spatial_order

CONVENTIONS = ("disk", "sphere")
INERTIA_FACTOR = {"disk": 0.5, "sphere": 0.4}


def _float_array(name: str, value, shape: tuple) -> np.ndarray:
    """``value`` as a C-contiguous float64 array of ``shape`` (-1 = any), finite, or a one-line error."""
    try:
        arr = np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise fail(name, value, "not an array of numbers") from None
    if arr.ndim != len(shape) or any(s not in (-1, a) for s, a in zip(shape, arr.shape)):
        want = "(" + ", ".join("N" if s == -1 else str(s) for s in shape) + ")"
        raise fail(name, f"array of shape {arr.shape}", f"expected shape {want}")
    bad = ~np.isfinite(arr)
    if bad.any():
        idx = tuple(int(k) for k in np.argwhere(bad)[0])
        raise fail(f"{name}[{', '.join(map(str, idx))}]", float(arr[idx]), "must be finite")
    return arr


def _index_array(name: str, value) -> np.ndarray:
    arr = np.asarray(value)
    if arr.ndim != 1:
        raise fail(name, f"array of shape {arr.shape}", "expected a 1D array of indices")
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        if not np.all(np.equal(np.mod(arr, 1), 0)):
            raise fail(name, arr[np.argmax(np.mod(arr, 1) != 0)], "indices must be integers")
    return np.ascontiguousarray(arr, dtype=np.int64)


def _check_length(name: str, arr: np.ndarray, n: int, reference: str = "radii", what: str = "particle") -> None:
    """A one-line error naming both arrays and both lengths unless ``arr`` has ``n`` rows, as ``reference`` has."""
    if arr.shape[0] != n:
        raise fail(f"{name}, {reference}", f"lengths {arr.shape[0]}, {n}", f"expected one entry per {what} in each")


@dataclass(frozen=True, eq=False)
class Contacts:
    """Contacts of a packing, one row per touching pair.

    i, j   : (M,) int64 particle indices (not ids), i != j
    force  : (M, 2) force on i from j (normal + tangential), reduced units
    spring : (M, 2) tangential spring history ξ of the pair, stored as seen from i
             (the spring seen from j is −ξ); zeros when unknown (imported data)
    """

    i: np.ndarray
    j: np.ndarray
    force: np.ndarray | None = None
    spring: np.ndarray | None = None

    def __post_init__(self):
        i = _index_array("contacts.i", self.i)
        j = _index_array("contacts.j", self.j)
        m = i.shape[0]
        _check_length("contacts.j", j, m, "contacts.i", "contact")
        force = np.zeros((m, 2)) if self.force is None else _float_array("contacts.force", self.force, (-1, 2))
        spring = np.zeros((m, 2)) if self.spring is None else _float_array("contacts.spring", self.spring, (-1, 2))
        _check_length("contacts.force", force, m, "contacts.i", "contact")
        _check_length("contacts.spring", spring, m, "contacts.i", "contact")
        same = np.nonzero(i == j)[0]
        if same.size:
            raise fail(f"contacts.j[{same[0]}]", int(j[same[0]]), "a particle cannot touch itself")
        object.__setattr__(self, "i", i)
        object.__setattr__(self, "j", j)
        object.__setattr__(self, "force", force)
        object.__setattr__(self, "spring", spring)

    @classmethod
    def empty(cls) -> "Contacts":
        return cls(i=np.zeros(0, np.int64), j=np.zeros(0, np.int64))

    def __len__(self) -> int:
        return int(self.i.shape[0])

    def _check_indices(self, n: int) -> None:
        for name, arr in (("contacts.i", self.i), ("contacts.j", self.j)):
            bad = np.nonzero((arr < 0) | (arr >= n))[0]
            if bad.size:
                raise fail(f"{name}[{bad[0]}]", int(arr[bad[0]]), f"not a particle index in [0, {n})")


@dataclass(frozen=True, eq=False)
class WallContacts:
    """Contacts of particles with the frame walls of a non-periodic packing (an experiment's, or a walled simulation).

    i      : (M,) int64 particle index
    point  : (M, 2) contact point on the wall
    force  : (M, 2) force on particle i from the wall
    spring : (M, 2) tangential spring history of the contact, as LAMMPS ``fix wall/gran hertz/history`` keeps
             it (length units); zeros when unknown (an experiment's frame)
    """

    i: np.ndarray
    point: np.ndarray
    force: np.ndarray
    spring: np.ndarray | None = None

    def __post_init__(self):
        i = _index_array("wall_contacts.i", self.i)
        m = i.shape[0]
        point = _float_array("wall_contacts.point", self.point, (-1, 2))
        force = _float_array("wall_contacts.force", self.force, (-1, 2))
        spring = (np.zeros((m, 2)) if self.spring is None
                  else _float_array("wall_contacts.spring", self.spring, (-1, 2)))
        _check_length("wall_contacts.point", point, m, "wall_contacts.i", "contact")
        _check_length("wall_contacts.force", force, m, "wall_contacts.i", "contact")
        _check_length("wall_contacts.spring", spring, m, "wall_contacts.i", "contact")
        object.__setattr__(self, "i", i)
        object.__setattr__(self, "point", point)
        object.__setattr__(self, "force", force)
        object.__setattr__(self, "spring", spring)

    @classmethod
    def empty(cls) -> "WallContacts":
        return cls(i=np.zeros(0, np.int64), point=np.zeros((0, 2)), force=np.zeros((0, 2)))

    def __len__(self) -> int:
        return int(self.i.shape[0])

    def _check_indices(self, n: int) -> None:
        bad = np.nonzero((self.i < 0) | (self.i >= n))[0]
        if bad.size:
            raise fail(f"wall_contacts.i[{bad[0]}]", int(self.i[bad[0]]), f"not a particle index in [0, {n})")


@dataclass(frozen=True, eq=False)
class Packing:
    """A 2D packing of disks: periodic in x and y (default), or a walled frame (``periodic=False``).

    box        : (Lx, Ly) box lengths; the box is [0, Lx) x [0, Ly) (periodic: in x and y)
    positions  : (N, 2) disk centres, wrapped into the box on construction
    radii      : (N,) radii, > 0
    velocities : (N, 2), default zeros;  omegas : (N,) angular velocity about z, default zeros
    masses     : (N,), default ρπr² ("disk") or ρ·4/3·πr³ ("sphere") with ρ = ``density``
    inertia    : (N,), default ½ m r² ("disk") or 0.4 m r² ("sphere")
    ids        : (N,) int64 particle ids (default 0..N-1); kept through saves and imports
    contacts   : ``Contacts`` (touching pairs with forces and spring history), default none
    metadata   : free-form dict of JSON-serialisable values, saved with the packing
    periodic   : True (simulations). False for walled frames (experiments): the box is then the
                 frame [0, Lx] x [0, Ly], positions must lie inside it and are not wrapped, and
                 branch vectors are plain differences
    wall_contacts : ``WallContacts`` (forces from the frame walls), only when not periodic
    """

    box: tuple
    positions: np.ndarray
    radii: np.ndarray
    velocities: np.ndarray | None = None
    omegas: np.ndarray | None = None
    masses: np.ndarray | None = None
    inertia: np.ndarray | None = None
    ids: np.ndarray | None = None
    contacts: Contacts | None = None
    convention: str = "disk"
    density: float = 1.0
    metadata: dict = field(default_factory=dict)
    periodic: bool = True
    wall_contacts: "WallContacts | None" = None

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        if self.convention not in CONVENTIONS:
            raise fail("convention", self.convention, f"expected one of {CONVENTIONS}")
        density = float(self.density)
        if not (np.isfinite(density) and density > 0):
            raise fail("density", self.density, "must be a positive finite number")
        box = _float_array("box", self.box, (2,))
        if np.any(box <= 0):
            raise fail("box", tuple(float(b) for b in box), "box lengths must be positive")
        radii = _float_array("radii", self.radii, (-1,))
        n = radii.shape[0]
        if n == 0:
            raise fail("radii", "empty array", "a packing needs at least one particle")
        bad = np.nonzero(radii <= 0)[0]
        if bad.size:
            raise fail(f"radii[{bad[0]}]", float(radii[bad[0]]), "radii must be positive")
        if self.periodic and np.any(box < 4.0 * radii.max()):
            raise fail("box", tuple(float(b) for b in box),
                       f"smaller than two largest diameters (2 x {2 * radii.max():g}); the periodic images would touch")
        positions = _float_array("positions", self.positions, (-1, 2))
        _check_length("positions", positions, n)
        if self.periodic:
            positions = np.mod(positions, box)
            positions[positions >= box] = 0.0  # np.mod can round up to L for tiny negative inputs
        else:
            outside = np.nonzero(np.any((positions < 0) | (positions > box), axis=1))[0]
            if outside.size:
                k = outside[0]
                raise fail(f"positions[{k}]", tuple(positions[k]), f"outside the frame [0, {box[0]:g}] x [0, {box[1]:g}]")
        velocities = np.zeros((n, 2)) if self.velocities is None else _float_array("velocities", self.velocities, (-1, 2))
        _check_length("velocities", velocities, n)
        omegas = np.zeros(n) if self.omegas is None else _float_array("omegas", self.omegas, (-1,))
        _check_length("omegas", omegas, n)
        if self.masses is None:
            masses = default_masses(radii, self.convention, density)
        else:
            masses = _float_array("masses", self.masses, (-1,))
            _check_length("masses", masses, n)
            bad = np.nonzero(masses <= 0)[0]
            if bad.size:
                raise fail(f"masses[{bad[0]}]", float(masses[bad[0]]), "masses must be positive")
        if self.inertia is None:
            inertia = INERTIA_FACTOR[self.convention] * masses * radii * radii
        else:
            inertia = _float_array("inertia", self.inertia, (-1,))
            _check_length("inertia", inertia, n)
            bad = np.nonzero(inertia <= 0)[0]
            if bad.size:
                raise fail(f"inertia[{bad[0]}]", float(inertia[bad[0]]), "moments of inertia must be positive")
        ids = np.arange(n, dtype=np.int64) if self.ids is None else _index_array("ids", self.ids)
        _check_length("ids", ids, n)
        if np.unique(ids).shape[0] != n:
            raise fail("ids", "array with repeated values", "particle ids must be unique")
        contacts = Contacts.empty() if self.contacts is None else self.contacts
        if not isinstance(contacts, Contacts):
            raise fail("contacts", type(contacts).__name__, "expected a jamstress.Contacts")
        contacts._check_indices(n)
        walls = WallContacts.empty() if self.wall_contacts is None else self.wall_contacts
        if not isinstance(walls, WallContacts):
            raise fail("wall_contacts", type(walls).__name__, "expected a jamstress.WallContacts")
        if len(walls) and self.periodic:
            raise fail("wall_contacts", f"{len(walls)} contacts", "a periodic packing has no walls (use periodic=False)")
        walls._check_indices(n)
        if not isinstance(self.metadata, dict):
            raise fail("metadata", type(self.metadata).__name__, "expected a dict")
        set_("box", (float(box[0]), float(box[1])))
        set_("density", density)
        for name, arr in (("positions", positions), ("radii", radii), ("velocities", velocities),
                          ("omegas", omegas), ("masses", masses), ("inertia", inertia), ("ids", ids)):
            set_(name, arr)
        set_("contacts", contacts)
        set_("wall_contacts", walls)
        set_("periodic", bool(self.periodic))

    # ------------------------------------------------------------------ derived quantities
    @property
    def n(self) -> int:
        return int(self.radii.shape[0])

    @property
    def area(self) -> float:
        return self.box[0] * self.box[1]

    @property
    def packing_fraction(self) -> float:
        """Σ πr² / (Lx Ly)."""
        return float(np.pi * np.sum(self.radii**2) / self.area)

    def replace(self, **changes) -> "Packing":
        """A copy with some fields replaced (validated again)."""
        return dataclasses.replace(self, **changes)

    # ------------------------------------------------------------------ construction
    @classmethod
    def random(cls, n: int, packing_fraction: float, seed: int, *, radii=(0.35, 0.49),
               fractions=(0.5, 0.5), aspect_ratio: float = 1.0, convention: str = "disk",
               density: float = 1.0, max_attempts_per_particle: int = 10_000,
               walled: bool = False) -> "Packing":
        """N disks at random, no overlap and no contact, in a box sized for ``packing_fraction``.

        Radii are drawn with exactly round(n·fraction) disks of each size (the last size takes
        the rest), shuffled with ``seed``; positions by random sequential addition, largest disks
        first. Reproducible from ``seed``. Raises if the density cannot be reached (random
        sequential addition saturates near φ ≈ 0.5; compress from a dilute state instead).

        ``walled``: a frame inside four walls (``periodic=False``), for the biaxial apparatus: the
        same disks padded by the largest radius on every side, so that none touches a wall; the
        frame's packing fraction is then that much below ``packing_fraction``
        (φ · L_x L_y / ((L_x + 2R_max)(L_y + 2R_max))).
        """
        n = int(n)
        if n < 1:
            raise fail("n", n, "need at least one particle")
        phi = float(packing_fraction)
        if not (0 < phi < 1):
            raise fail("packing_fraction", packing_fraction, "must be in (0, 1)")
        sizes = _float_array("radii", radii, (-1,))
        weights = _float_array("fractions", fractions, (-1,))
        if sizes.shape != weights.shape:
            raise fail("fractions", tuple(weights), f"need one fraction per radius ({sizes.shape[0]})")
        if np.any(sizes <= 0):
            raise fail("radii", tuple(sizes), "radii must be positive")
        if np.any(weights < 0) or not np.isclose(weights.sum(), 1.0):
            raise fail("fractions", tuple(weights), "fractions must be non-negative and sum to 1")
        if not (np.isfinite(aspect_ratio) and aspect_ratio > 0):
            raise fail("aspect_ratio", aspect_ratio, "must be a positive number (Lx / Ly)")
        counts = np.floor(weights * n + 0.5).astype(np.int64)
        counts[-1] = n - counts[:-1].sum()
        if counts[-1] < 0:
            raise fail("fractions", tuple(weights), f"cannot split {n} particles this way")
        rng = np.random.default_rng(seed)
        r = rng.permutation(np.repeat(sizes, counts))
        area = np.pi * np.sum(r * r) / phi
        ly = np.sqrt(area / aspect_ratio)
        box = np.array([aspect_ratio * ly, ly])
        if np.any(box < 4.0 * r.max()):
            raise fail("n", n, f"too few particles for a periodic box at packing_fraction {phi:g}")
        order = np.argsort(-r, kind="stable")
        positions = np.zeros((n, 2))
        ncell = np.maximum((box // (2.0 * r.max())).astype(np.int64), 1)
        head = -np.ones(ncell[0] * ncell[1], np.int64)
        nxt = -np.ones(n, np.int64)
        placed = 0
        attempts = 0
        batch = max(1024, 4 * n)
        while placed < n:
            trial = rng.random((batch, 2)) * box
            placed, used = _rsa_place(positions, r, order, placed, trial, box, ncell, head, nxt)
            attempts += used
            if placed < n and attempts > max_attempts_per_particle * n:
                raise fail("packing_fraction", phi,
                           f"placed only {placed} of {n} disks without contact after {attempts} attempts; "
                           "random sequential addition saturates near 0.5, start dilute and compress")
        packing = cls(box=tuple(box), positions=positions, radii=r, convention=convention, density=density,
                      metadata={"created_by": "Packing.random", "seed": int(seed), "packing_fraction": phi}
                      ).spatially_sorted()
        if not walled:
            return packing
        pad = float(r.max())
        frame = (box[0] + 2 * pad, box[1] + 2 * pad)
        return packing.replace(box=frame, positions=packing.positions + pad, periodic=False,
                               metadata={**packing.metadata, "walled": True,
                                         "packing_fraction": float(np.pi * np.sum(r * r) / (frame[0] * frame[1])),
                                         "packing_fraction_before_padding": phi})

    def spatially_sorted(self, cell: float | None = None) -> "Packing":
        """The same packing with particles renumbered along a serpentine path through square cells
        (``neighbors.spatial_order``), the order the engine keeps internally.

        Neighbouring disks get nearby indices. Ids travel with the particles; contacts are renumbered.
        ``cell`` defaults to twice the largest radius.
        """
        cell = 2.0 * float(self.radii.max()) if cell is None else float(cell)
        order = spatial_order(self.positions, self.box, cell)
        new_index = np.empty_like(order)
        new_index[order] = np.arange(order.shape[0])
        c = self.contacts
        contacts = Contacts(i=new_index[c.i], j=new_index[c.j], force=c.force, spring=c.spring)
        w = self.wall_contacts
        walls = WallContacts(i=new_index[w.i], point=w.point, force=w.force, spring=w.spring)
        return self.replace(positions=self.positions[order], radii=self.radii[order],
                            velocities=self.velocities[order], omegas=self.omegas[order], masses=self.masses[order],
                            inertia=self.inertia[order], ids=self.ids[order], contacts=contacts, wall_contacts=walls)

    # ------------------------------------------------------------------ files
    def to_record(self) -> dict:
        """The packing as a plain dict of arrays and scalars (what ``h5`` writes; ``from_record`` reads it)."""
        record = {name: getattr(self, name) for name in h5.PARTICLE_FIELDS}
        record.update(box=tuple(self.box), convention=self.convention, density=self.density, periodic=self.periodic,
                      metadata=dict(self.metadata),
                      contacts={name: getattr(self.contacts, name) for name in h5.CONTACT_FIELDS},
                      wall_contacts={name: getattr(self.wall_contacts, name) for name in h5.WALL_FIELDS})
        return record

    @classmethod
    def from_record(cls, record: dict) -> "Packing":
        walls = record.get("wall_contacts")
        return cls(**{name: record[name] for name in h5.PARTICLE_FIELDS}, box=tuple(record["box"]),
                   contacts=Contacts(**record["contacts"]), convention=record["convention"], density=record["density"],
                   metadata=record["metadata"], periodic=record["periodic"],
                   wall_contacts=None if walls is None else WallContacts(**walls))

    def save(self, path, *, model=None, metadata: dict | None = None) -> Path:
        """Write to HDF5 atomically (see docs/hdf5_schema.md), with the model (a HertzMindlin) if given."""
        return h5.save_packing(path, self.to_record(), model=None if model is None else model.to_dict(),
                               metadata=metadata)

    @classmethod
    def load(cls, path) -> "Packing":
        """Read a packing written by ``save`` (or by a simulation checkpoint)."""
        record = h5.load_packing_record(path)
        try:
            return cls.from_record(record)
        except JamstressError as exc:
            raise JamstressError(f"{path}: {exc}") from None


def default_masses(radii: np.ndarray, convention: str, density: float) -> np.ndarray:
    """ρπr² (disk, LAMMPS ``set density/disc``) or ρ·4/3·πr³ (sphere, LAMMPS ``read_data``)."""
    if convention == "disk":
        return np.pi * radii * radii * density
    return 4.0 * np.pi / 3.0 * radii * radii * radii * density


@numba.njit(cache=True)
def _rsa_place(positions, radii, order, placed, trial, box, ncell, head, nxt):
    """Random sequential addition: place particles order[placed:], consuming trial points.

    Returns (number placed so far, trial points consumed). A trial point is accepted when the
    disk touches no placed disk (centre distance > sum of radii, periodic minimum image).
    """
    n = radii.shape[0]
    used = 0
    lx, ly = box[0], box[1]
    ncx, ncy = ncell[0], ncell[1]
    while placed < n and used < trial.shape[0]:
        p = order[placed]
        x, y = trial[used, 0], trial[used, 1]
        used += 1
        cx = min(int(x / lx * ncx), ncx - 1)
        cy = min(int(y / ly * ncy), ncy - 1)
        ok = True
        for ox in range(-1, 2):
            if not ok:
                break
            for oy in range(-1, 2):
                if not ok:
                    break
                c = ((cx + ox) % ncx) + ncx * ((cy + oy) % ncy)
                q = head[c]
                while q >= 0:
                    dx = x - positions[q, 0]
                    dy = y - positions[q, 1]
                    dx = min_image(dx, lx)
                    dy = min_image(dy, ly)
                    s = radii[p] + radii[q]
                    if dx * dx + dy * dy <= s * s:
                        ok = False
                        break
                    q = nxt[q]
                # with fewer than 3 cells along an axis the offsets revisit cells: harmless
        if ok:
            positions[p, 0] = x
            positions[p, 1] = y
            c = cx + ncx * cy
            nxt[p] = head[c]
            head[c] = p
            placed += 1
    return placed, used
