"""Image files (imageio: 8/16-bit PNG, TIFF, JPEG) to and from the model's arrays.

A file stores the picture as seen: its first row is the top of the picture. The model's arrays
have rows along +y (``image[r, c]`` at y = (r + ½)/ppu), so reading flips the rows and writing
flips them back. Values are scaled to [0, 1] by the file's integer range (255 or 65535; floats
are kept). Colour pictures: ``channel`` picks one channel (0 red, 1 green, 2 blue), as in PeGS'
example photographs where one channel shows the disks and another the fringes; without it a
colour picture is an error rather than a silent mix.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from ..errors import JamstressError, fail


def read_image(path, channel: int | None = None) -> np.ndarray:
    """(rows, columns) float64 in [0, 1], rows along +y (module docstring)."""
    import imageio.v3 as iio

    path = Path(path)
    if not path.exists():
        raise JamstressError(f"{path}: no such image file")
    if path.is_dir():
        raise JamstressError(f"{path}: is a directory, expected an image file")
    try:
        raw = np.asarray(iio.imread(path))
    except Exception as exc:  # imageio raises many types for unreadable input
        text = str(exc).splitlines()[0] if str(exc) else ""
        raise JamstressError(f"{path}: not a readable image ({type(exc).__name__}: {text[:80]})") from None
    if raw.ndim == 3 and raw.shape[0] in (1, 2, 3, 4) and raw.shape[-1] not in (1, 2, 3, 4):
        raw = raw[0]  # a multi-page file: its first page
    if raw.ndim == 3:
        if channel is None:
            if raw.shape[2] == 1:
                raw = raw[:, :, 0]
            else:
                raise JamstressError(f"{path}: a colour picture with {raw.shape[2]} channels: pick one with channel "
                                     "(0 red, 1 green, 2 blue)")
        else:
            if not (0 <= int(channel) < raw.shape[2]):
                raise fail("channel", channel, f"{path} has channels 0..{raw.shape[2] - 1}")
            raw = raw[:, :, int(channel)]
    elif channel not in (None, 0):
        raise fail("channel", channel, f"{path} is a grey picture (one channel)")
    if raw.ndim != 2:
        raise JamstressError(f"{path}: an image of shape {raw.shape}, expected a 2D picture")
    if np.issubdtype(raw.dtype, np.integer):
        img = raw.astype(np.float64) / float(np.iinfo(raw.dtype).max)
    else:
        img = raw.astype(np.float64)
    return np.ascontiguousarray(img[::-1])


def write_image(path, image, bits: int = 16) -> Path:
    """Write a [0, 1] image (rows along +y) as an 8- or 16-bit grey file, atomically."""
    import imageio.v3 as iio

    if bits not in (8, 16):
        raise fail("bits", bits, "expected 8 or 16")
    path = Path(path)
    if path.is_dir():
        raise JamstressError(f"{path}: is a directory, expected a file name")
    if not path.parent.exists():
        raise JamstressError(f"{path}: directory {path.parent} does not exist")
    img = np.clip(np.asarray(image, np.float64), 0.0, 1.0)[::-1]
    top = 255 if bits == 8 else 65535
    data = np.rint(img * top).astype(np.uint8 if bits == 8 else np.uint16)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        iio.imwrite(tmp, data, extension=path.suffix or ".png")
        os.replace(tmp, path)
    except Exception as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, JamstressError):
            raise
        raise JamstressError(f"{path}: cannot write this image ({type(exc).__name__}: {str(exc)[:80]})") from None
    return path
