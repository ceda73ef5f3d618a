"""The functions behind ``jamstress photoelastic render|solve`` (the CLI only parses options)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import JamstressError
from ..packing import Contacts, Packing


def render_command(packing_file, out, *, ppu: float, f_sigma: float, psf: float = 0.0, noise: float = 0.0,
                   seed: int = 0, bright_field: bool = False, supersample: int = 1, bits: int = 16) -> str:
    from .forward import render
    from .images import write_image

    packing = Packing.load(packing_file)
    image = render(packing, ppu, f_sigma, psf_sigma=psf, noise=noise, seed=seed, bright_field=bright_field,
                   supersample=supersample)
    write_image(out, image, bits=bits)
    return f"{out}: {image.shape[1]} x {image.shape[0]} px, {packing.n} disks, max intensity {image.max():.3f}"


def solve_command(image_file, out, *, ppu: float | None, f_sigma: float, packing_file=None, normal_file=None,
                  channel: int | None = None, normal_channel: int | None = None, psf: float = 0.0,
                  bright_field: bool = False, workers: int = 1, pixel_stride: int = 1, quiet: bool = False,
                  radii_px=None, contact_g2: float | None = None) -> str:
    """Solve an image for contact forces; geometry from ``packing_file`` or detected in ``normal_file``."""
    from .images import read_image
    from .inversion import solve

    if (packing_file is None) == (normal_file is None):
        raise JamstressError("solve: give exactly one of --packing (known geometry) or --normal (detect the disks)")
    image = read_image(image_file, channel)
    detection = None
    if packing_file is not None:
        if ppu is None:
            raise JamstressError("solve: --ppu is needed with --packing (pixels per length unit of the packing)")
        packing = Packing.load(packing_file)
        packing = packing.replace(contacts=Contacts(i=packing.contacts.i, j=packing.contacts.j))
    else:
        from .detect import detect_packing

        normal = read_image(normal_file, normal_channel)
        if normal.shape != image.shape:
            raise JamstressError(f"{normal_file}: {normal.shape[1]} x {normal.shape[0]} px, the fringe image "
                                 f"{image_file} is {image.shape[1]} x {image.shape[0]} px")
        detection = detect_packing(normal, image, radii_px=radii_px, contact_g2=contact_g2)
        packing, ppu = detection.packing, detection.pixels_per_unit
    sol = solve(image, packing, pixels_per_unit=ppu, f_sigma=f_sigma, psf_sigma=psf, bright_field=bright_field,
                workers=workers, pixel_stride=pixel_stride, progress=not quiet)
    meta = dict(sol.packing.metadata)
    meta["photoelastic"]["image"] = str(image_file)
    result = sol.packing.replace(metadata=meta)
    save_solution(out, result, sol)
    flagged = int(np.count_nonzero(sol.flags))
    text = (f"{out}: {packing.n} disks, {len(packing.contacts)} contacts, {len(packing.wall_contacts)} wall contacts; "
            f"median pixel residual {np.nanmedian(sol.residual):.4f}, {flagged} disks flagged; "
            f"{sol.seconds:.1f} s ({1e3 * sol.seconds / max(packing.n, 1):.0f} ms per disk)")
    if detection is not None:
        text += f"; detection: {detection.summary()}"
    return text


def save_solution(out, packing: Packing, sol) -> Path:
    """The solved packing (readable by ``jamstress analyze``) with the per-disk fit in group
    /photoelastic (residual, flags, mismatch, side_forces, evaluations); written to a temporary
    file beside ``out`` and renamed, so a failure leaves no partial file."""
    import os
    import tempfile

    import h5py

    path = Path(out)
    if path.is_dir() or not path.parent.exists():
        raise JamstressError(f"{path}: not a writable file name")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".h5", dir=path.parent)
    os.close(fd)
    try:
        packing.save(tmp)
        with h5py.File(tmp, "a") as f:
            g = f.create_group("photoelastic")
            for name, value in (("residual", sol.residual), ("flags", sol.flags), ("mismatch", sol.mismatch),
                                ("side_forces", sol.side_forces), ("evaluations", sol.evaluations)):
                g[name] = value
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path
