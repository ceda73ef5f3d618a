"""Figures: force-chain maps, S_P(k), S_τ(k) and V_P(R).

Everything draws on a matplotlib ``Axes`` (a new figure when ``ax`` is None) with the Agg
backend, and returns the axes; nothing calls ``plt.show``. Axis labels carry reduced units:
length in the units of the packing (k in 1/length), force in reduced force units, so the 2D
stress and pressure are force/length, S_P = A⟨|P_k|²⟩ and S_τ are force², V_P is force²/length².

Force chains: a contact is "strong" when |F_ij| ≥ threshold (default: the mean |F_ij| over all
particle–particle contacts). Each strong contact is a line between the two centres, width
∝ |F_ij|. In a periodic box the bond x_i → x_i − r_ij (minimum image) is cut where it crosses
the box edges and every piece is drawn shifted back into the box, so a bond across one edge
becomes two segments (three for a bond through a corner region) and every drawn point lies in
[0, Lx] x [0, Ly]. Walled frames draw the frame, and wall contacts as lines from the centre to
the contact point (same threshold and width scale, another colour).
"""

from __future__ import annotations

import sys

import matplotlib

if "matplotlib.pyplot" not in sys.modules:  # a session that already chose a backend keeps it
    matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import EllipseCollection, LineCollection  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from .errors import fail  # noqa: E402

FORCE_CHAIN_GID = "force_chains"
WALL_CONTACT_GID = "wall_contacts"
DISK_GID = "disks"

K_LABEL = r"wavenumber $k$ (1/length, reduced units)"
R_LABEL = r"circle radius $R$ (length, reduced units)"


def _axes(ax, figsize=(5.0, 4.0)):
    if ax is not None:
        return ax
    fig = plt.figure(figsize=figsize)
    return fig.add_subplot(111)


# ---------------------------------------------------------------------------- force chains
def periodic_pieces(start, vec, box):
    """Cut segments start → start + vec (start inside the box, |vec| < L/2 per axis) at the box
    edges and shift every piece into the box.

    Returns (segments (P, 2, 2), owner (P,)) with owner the index of the segment each piece
    belongs to. A piece is kept when its length is positive.
    """
    start = np.asarray(start, dtype=np.float64).reshape(-1, 2)
    vec = np.asarray(vec, dtype=np.float64).reshape(-1, 2)
    L = np.asarray(box, dtype=np.float64)
    m = start.shape[0]
    cuts = [np.zeros(m), np.ones(m)]
    with np.errstate(divide="ignore", invalid="ignore"):
        for a in range(2):
            for edge in (0.0, L[a]):
                s = (edge - start[:, a]) / vec[:, a]
                cuts.append(np.where(np.isfinite(s) & (s > 0) & (s < 1), s, 1.0))
    bp = np.sort(np.stack(cuts, axis=1), axis=1)
    lo, hi = bp[:, :-1], bp[:, 1:]
    keep = hi - lo > 1e-12
    owner = np.nonzero(keep)[0]
    lo, hi = lo[keep], hi[keep]
    a = start[owner] + lo[:, None] * vec[owner]
    b = start[owner] + hi[:, None] * vec[owner]
    shift = L * np.floor(0.5 * (a + b) / L)  # the image cell of the piece's midpoint
    a, b = a - shift, b - shift
    # rounding at the edges: clip into the closed box
    a = np.clip(a, 0.0, L)
    b = np.clip(b, 0.0, L)
    return np.stack([a, b], axis=1), owner


def strong_contacts(packing, threshold="mean"):
    """(mask, |F|, threshold value) of the particle contacts with |F_ij| ≥ threshold.

    ``threshold``: "mean" (⟨|F_ij|⟩ over contacts), "all" (every contact) or a force value.
    """
    from .stress import contact_geometry

    g = contact_geometry(packing)
    fmag = np.hypot(g.force[:, 0], g.force[:, 1])
    if isinstance(threshold, str):
        if threshold == "mean":
            t = float(fmag.mean())
        elif threshold == "all":
            t = -np.inf
        else:
            raise fail("threshold", threshold, "expected 'mean', 'all' or a force value")
    else:
        try:
            t = float(threshold)
        except (TypeError, ValueError):
            raise fail("threshold", threshold, "expected 'mean', 'all' or a force value") from None
        if not np.isfinite(t):
            raise fail("threshold", threshold, "must be finite")
    return fmag >= t, fmag, t, g


def force_chains(packing, ax=None, threshold="mean", *, max_width: float = 3.0, color="k",
                 wall_color="tab:red", disks: bool = True, disk_alpha: float = 0.12, disk_color="tab:blue",
                 frame: bool = True, region=None, title: str | None = None):
    """Map of the strong contact forces of one packing (see module doc); returns the axes.

    ``threshold``: "mean" (default, |F_ij| ≥ ⟨|F_ij|⟩), "all", or a force value.
    ``max_width``: line width (points) of the largest force; widths are ∝ |F|.
    ``disks``: draw the disks faintly (periodic images of disks cut by the box edges too).
    ``region``: (x0, y0, x1, y1) to outline, e.g. the analysis region of a walled frame.
    The force lines are one ``LineCollection`` with gid ``FORCE_CHAIN_GID``.
    """
    ax = _axes(ax, (6.0, 6.0 * packing.box[1] / packing.box[0]))
    strong, fmag, t, g = strong_contacts(packing, threshold)
    lx, ly = g.box
    periodic = g.periodic
    fscale = float(fmag.max()) if fmag.size else 1.0
    wall = getattr(packing, "wall_contacts", None)
    if wall is not None and len(wall):
        wmag = np.hypot(wall.force[:, 0], wall.force[:, 1])
        fscale = max(fscale, float(wmag.max()))
    fscale = fscale if fscale > 0 else 1.0
    idx = np.nonzero(strong)[0]
    start = g.positions[g.i[idx]]
    vec = -g.r[idx]
    if periodic:
        segs, owner = periodic_pieces(start, vec, g.box)
    else:
        segs, owner = np.stack([start, start + vec], axis=1), np.arange(idx.size)
    widths = max_width * fmag[idx][owner] / fscale
    if disks:
        x = np.asarray(packing.positions)
        r = np.asarray(packing.radii)
        if periodic:
            xs, rs = [x], [r]
            for sx in (-1, 0, 1):
                for sy in (-1, 0, 1):
                    if sx == sy == 0:
                        continue
                    y = x + np.array([sx * lx, sy * ly])
                    near = (y[:, 0] > -r) & (y[:, 0] < lx + r) & (y[:, 1] > -r) & (y[:, 1] < ly + r)
                    xs.append(y[near])
                    rs.append(r[near])
            x, r = np.concatenate(xs), np.concatenate(rs)
        ec = EllipseCollection(2 * r, 2 * r, np.zeros_like(r), units="xy", offsets=x, offset_transform=ax.transData,
                               facecolors=disk_color, edgecolors="none", alpha=disk_alpha)
        ec.set_gid(DISK_GID)
        ec.set_clip_on(True)
        ax.add_collection(ec)
    lc = LineCollection(segs, linewidths=widths, colors=color, capstyle="round")
    lc.set_gid(FORCE_CHAIN_GID)
    ax.add_collection(lc)
    if not periodic:
        if wall is not None and len(wall):
            wmag = np.hypot(wall.force[:, 0], wall.force[:, 1])
            ws = wmag >= t
            wsegs = np.stack([np.asarray(packing.positions)[wall.i[ws]], wall.point[ws]], axis=1)
            wl = LineCollection(wsegs, linewidths=max_width * wmag[ws] / fscale, colors=wall_color, capstyle="round")
            wl.set_gid(WALL_CONTACT_GID)
            ax.add_collection(wl)
    if frame:
        ax.add_patch(Rectangle((0, 0), lx, ly, fill=False, lw=1.2 if not periodic else 0.6,
                               ls="-" if not periodic else ":", edgecolor="0.3"))
    if region is not None:
        x0, y0, x1, y1 = (float(v) for v in region)
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, lw=0.8, ls="--", edgecolor="tab:green"))
    pad = 0.0 if periodic else 0.02 * max(lx, ly)
    ax.set_xlim(-pad, lx + pad)
    ax.set_ylim(-pad, ly + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (length, reduced units)")
    ax.set_ylabel("y (length, reduced units)")
    thr = r"$\langle|F|\rangle$" if threshold == "mean" else f"{t:.3g}"
    ax.set_title(title if title is not None else
                 f"force chains: {idx.size} of {len(g)} contacts with $|F| \\geq$ {thr} ({'periodic' if periodic else 'walled'})",
                 fontsize=9)
    return ax


# ---------------------------------------------------------------------------- spectra, variance
def guide_line(ax, x, y, power, label, anchor=0.5, factor=1.0, **kw):
    """A dashed line ∝ x^power through the data at the geometric position ``anchor`` of x."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    ok = np.isfinite(x) & np.isfinite(y) & (x > 0) & (y > 0)
    if ok.sum() < 2:
        return
    x, y = x[ok], y[ok]
    x0 = np.exp(np.log(x.min()) + anchor * (np.log(x.max()) - np.log(x.min())))
    y0 = np.exp(np.interp(np.log(x0), np.log(x), np.log(y))) * factor
    xs = np.geomspace(x.min(), x.max(), 50)
    ax.plot(xs, y0 * (xs / x0) ** power, ls="--", lw=1.0, label=label, **kw)


def errorbar(ax, x, y, err, label, **kw):
    """Points with error bars (a non-finite error draws none; lower bars kept above 0 for log axes), the style of
    the plots and the report."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    e = None if err is None else np.asarray(err, float)
    if e is not None:
        e = np.where(np.isfinite(e), e, 0.0)
        lower = np.minimum(e, 0.999 * np.abs(y))  # keep log axes finite
        e = np.stack([lower, e])
    ax.errorbar(x, y, yerr=e, fmt="o", ms=3.5, lw=1.0, capsize=2, label=label, **kw)


def log_axes(ax, xlabel: str, ylabel: str, legend_size: float = 8):
    """Log–log axes with their labels and a legend; returns the axes."""
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=legend_size)
    return ax


def plot_pressure_spectrum(spectrum, ax=None, *, guide: bool = True, label: str | None = None):
    """S_P(k) with error bars on log axes and a k⁻¹ guide line (ν = 1; the paper's frictional value)."""
    ax = _axes(ax)
    errorbar(ax, spectrum.k, spectrum.S, spectrum.stderr, label or r"$S_P(k)$")
    if guide:
        guide_line(ax, spectrum.k, spectrum.S, -1.0, r"$\propto k^{-1}$", color="0.4")
    return log_axes(ax, K_LABEL, r"$S_P(k) = A\langle|P_k|^2\rangle$ (force$^2$)")


def plot_torque_spectrum(spectrum, ax=None, *, guide: bool = True, label: str | None = None):
    """S_τ(k) on log axes with a k² guide line (hyperuniform torque density)."""
    ax = _axes(ax)
    errorbar(ax, spectrum.k, spectrum.S, spectrum.stderr, label or r"$S_\tau(k)$", color="tab:orange")
    if guide:
        guide_line(ax, spectrum.k, spectrum.S, 2.0, r"$\propto k^{2}$", anchor=0.2, color="0.4")
    return log_axes(ax, K_LABEL, r"$S_\tau(k) = A\langle|T_k|^2\rangle$ (force$^2$)")


def plot_pressure_variance(variance, ax=None, *, guides: bool = True, label: str | None = None):
    """V_P(R) on log axes with R⁻¹ (η = 1) and R⁻² (η = 2) guide lines."""
    ax = _axes(ax)
    errorbar(ax, variance.R, variance.V, variance.stderr, label or r"$V_P(R)$", color="tab:green")
    if guides:
        guide_line(ax, variance.R, variance.V, -1.0, r"$\propto R^{-1}$", factor=1.5, color="0.3")
        guide_line(ax, variance.R, variance.V, -2.0, r"$\propto R^{-2}$", factor=1 / 1.5, color="0.6")
    return log_axes(ax, R_LABEL, r"$V_P(R)$ (force$^2$/length$^2$)")


def plot_window_sums(R, V, stderr, ax=None, *, quantity: str = "torque", guide: float = 1.0):
    """The variance of a quantity summed over disk windows, (πR²)² V(R), on log axes with an R^guide line (the
    window-torque law: R^{d−1} = R¹ when every particle's net torque vanishes)."""
    ax = _axes(ax)
    factor = (np.pi * np.asarray(R, float) ** 2) ** 2
    symbol = r"\tau" if quantity == "torque" else "P"
    errorbar(ax, R, factor * np.asarray(V, float), factor * np.asarray(stderr, float),
             rf"$V_{{{symbol},\mathrm{{sum}}}}(R)$", color="tab:purple")
    guide_line(ax, R, factor * np.asarray(V, float), guide, rf"$\propto R^{{{guide:g}}}$", color="0.4")
    return log_axes(ax, R_LABEL, rf"$(\pi R^2)^2 V_{symbol}(R)$")


def plot_sector_spectra(k, S, stderr, theta, ax=None, *, quantity: str = "pressure"):
    """S_X(k, θ) of each angular sector (columns of S, stderr; ``theta`` their centres) on log axes."""
    ax = _axes(ax)
    symbol = r"\tau" if quantity == "torque" else "P"
    for a, t in enumerate(np.asarray(theta, float)):
        errorbar(ax, k, np.asarray(S)[:, a], np.asarray(stderr)[:, a], rf"$\theta = {np.degrees(t):.0f}°$",
                 color=f"C{a}")
    return log_axes(ax, K_LABEL, rf"$S_{symbol}(k, \theta)$ (force$^2$)")


def texts_off_canvas(fig, slack_px: float = 1.0) -> list[str]:
    """The visible texts of ``fig`` (titles, labels, tick labels, legends) whose drawn extent leaves its canvas."""
    from matplotlib.text import Text

    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    width, height = fig.canvas.get_width_height()
    not_drawn = set()  # tick labels of ticks outside the view limits exist but are not drawn
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            lo, hi = sorted(axis.get_view_interval())
            eps = 1e-9 * (hi - lo)
            for tick in axis.get_major_ticks() + axis.get_minor_ticks():
                if not lo - eps <= tick.get_loc() <= hi + eps:
                    not_drawn.update((id(tick.label1), id(tick.label2)))
    off = []
    for text in fig.findobj(Text):
        if id(text) in not_drawn or not text.get_visible() or not text.get_text().strip():
            continue
        box = text.get_window_extent(renderer)
        if box.x0 < -slack_px or box.y0 < -slack_px or box.x1 > width + slack_px or box.y1 > height + slack_px:
            off.append(text.get_text())
    return off


def fit_titles(fig) -> None:
    """Wrap every axes title and the suptitle that is wider than the canvas onto more lines, then lay out again."""
    import textwrap

    fig.tight_layout()
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    width = fig.canvas.get_width_height()[0]
    titles = [t for ax in fig.axes for t in (ax.title, ax._left_title, ax._right_title)]
    if getattr(fig, "_suptitle", None) is not None:
        titles.append(fig._suptitle)
    wrapped = False
    for t in titles:
        text = t.get_text()
        box = t.get_window_extent(renderer)
        centre = 0.5 * (box.x0 + box.x1)
        room = 2.0 * min(centre, width - centre)  # the widest text centred there that stays on the canvas
        if text and box.width > 0.98 * room:
            chars = max(20, int(len(text) * 0.9 * room / max(box.width, 1.0)))
            t.set_text(textwrap.fill(text, chars))
            wrapped = True
    if wrapped:
        fig.tight_layout()


def save_figure(ax_or_fig, stem, formats=("png", "pdf"), dpi: int = 150) -> list:
    """Save to ``stem.<fmt>`` for each format (titles wider than the canvas wrapped: ``fit_titles``), close the
    figure, return the paths."""
    from pathlib import Path

    fig = ax_or_fig.figure if hasattr(ax_or_fig, "figure") and not hasattr(ax_or_fig, "savefig") else ax_or_fig
    fit_titles(fig)
    out = []
    for fmt in formats:
        path = Path(f"{stem}.{fmt}")
        fig.savefig(path, dpi=dpi)
        out.append(path)
    plt.close(fig)
    return out
