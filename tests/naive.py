"""Slow, obvious reference implementations for the tests (no numba, no neighbor lists)."""

import math

import numpy as np

# --- engine references ---


def min_image(d, box):
    """Minimum-image vector(s) for a periodic box (Lx, Ly)."""
    box = np.asarray(box, dtype=float)
    return d - box * np.round(d / box)


def lever_arms(kind, r, ri, rj):
    delta = ri + rj - r
    return {"seed": (r / 2, r / 2), "lammps": (ri, rj), "contact": (ri - delta / 2, rj - delta / 2)}[kind]


def pair_contact(xi, xj, vi, vj, wi, wj, ri, rj, mi, mj, spring, model, dt, box, update=True):
    """DESIGN.md §2.2 (or §2.2b for a restitution model) for one pair, written with vectors.
    Returns (F_on_i, tau_i, tau_j, new_spring, touching)."""
    d = min_image(np.asarray(xi, float) - np.asarray(xj, float), box)
    r = float(np.hypot(*d))
    if r >= ri + rj:
        return np.zeros(2), 0.0, 0.0, np.zeros(2), False
    if model.damping != "viscoelastic":
        return restitution_contact(d, r, np.asarray(vi, float) - np.asarray(vj, float), wi, wj, ri, rj, mi, mj,
                                   spring, model, dt, update)
    n = d / r
    delta = ri + rj - r
    vr = np.asarray(vi, float) - np.asarray(vj, float)
    vn = (vr @ n) * n
    vt = vr - vn
    ai, aj = lever_arms(model.lever_arm, r, ri, rj)
    z_cross_n = np.array([-n[1], n[0]])
    v_slip = vt - (ai * wi + aj * wj) * z_cross_n
    meff = mi * mj / (mi + mj)
    root = math.sqrt(delta * ri * rj / (ri + rj))
    fn_vec = root * (model.kn * delta - meff * model.gamma_n * (vr @ n)) * n
    xi_s = np.array(spring, float)
    if update:
        xi_s = xi_s + v_slip * dt
    shrmag = float(np.hypot(*xi_s))
    if update:
        xi_s = xi_s - (xi_s @ n) * n
    kt, gt = model.effective_kt, model.effective_gamma_t
    ft = -root * (kt * xi_s + meff * gt * v_slip)
    cap = model.mu * float(np.hypot(*fn_vec))
    fs = float(np.hypot(*ft))
    if fs > cap:
        if shrmag != 0.0:
            xi_s = (cap / fs) * (xi_s + meff * gt * v_slip / kt) - meff * gt * v_slip / kt
            ft = ft * cap / fs
        else:
            ft = np.zeros(2)
    t = d[0] * ft[1] - d[1] * ft[0]
    return fn_vec + ft, -ai * t / r, -aj * t / r, xi_s, True


def restitution_contact(d, r, vr, wi, wj, ri, rj, mi, mj, spring, model, dt, update):
    """LAMMPS pair granular (hertz, damping coeff_restitution, tangential mindlin) for one touching pair:
    η = β √(m_eff F_ne/δ) with β = −√(3/2)·2√(5/6) ln e/√(π² + ln² e), the history turned onto the tangent
    plane at constant length before its increment, torque arms R − δ/2 (lever arm "lammps")."""
    n = d / r
    delta = ri + rj - r
    vt = vr - (vr @ n) * n
    slip_i, slip_j = lever_arms(model.lever_arm, r, ri, rj)
    turn_i, turn_j = (ri - delta / 2, rj - delta / 2) if model.lever_arm == "lammps" else (slip_i, slip_j)
    v_slip = vt - (slip_i * wi + slip_j * wj) * np.array([-n[1], n[0]])
    a = math.sqrt(delta * ri * rj / (ri + rj))
    meff = mi * mj / (mi + mj)
    log_e = math.log(model.restitution)
    beta = -math.sqrt(1.5) * 2 * math.sqrt(5 / 6) * log_e / math.sqrt(math.pi**2 + log_e**2)
    f_elastic = model.kn * a * delta
    eta = beta * math.sqrt(meff * f_elastic / delta)
    fn = f_elastic - eta * (vr @ n)
    cap = model.mu * abs(fn)
    k, eta_t = model.effective_kt * a, model.effective_x_gamma_t * eta
    xi_s = np.array(spring, float)
    if update:
        if abs(xi_s @ n) * k > 1e-10 * cap:
            turned = xi_s - (xi_s @ n) * n
            xi_s = turned * float(np.hypot(*xi_s)) / float(np.hypot(*turned))
        xi_s = xi_s + v_slip * dt
    ft = -k * xi_s - eta_t * v_slip
    if float(np.hypot(*ft)) > cap:
        if float(np.hypot(*xi_s)) != 0.0:
            ft = ft * cap / float(np.hypot(*ft))
            xi_s = -(ft + eta_t * v_slip) / k
        else:
            ft = np.zeros(2)
    t = n[0] * ft[1] - n[1] * ft[0]
    return fn * n + ft, -turn_i * t, -turn_j * t, xi_s, True


def all_forces(pos, vel, omega, radii, mass, box, springs, model, dt, update=True):
    """Forces (N,2), torques (N,) over all pairs i<j; springs: dict (i, j) -> spring seen from i (updated copy)."""
    n = len(radii)
    force = np.zeros((n, 2))
    torque = np.zeros(n)
    new = {}
    for i in range(n):
        for j in range(i + 1, n):
            f, ti, tj, s, touching = pair_contact(pos[i], pos[j], vel[i], vel[j], omega[i], omega[j], radii[i], radii[j],
                                                  mass[i], mass[j], springs.get((i, j), np.zeros(2)), model, dt, box, update)
            if touching:
                force[i] += f
                force[j] -= f
                torque[i] += ti
                torque[j] += tj
                new[(i, j)] = s
    return force, torque, new


def hertz_energy(pos, radii, box, kn):
    """Elastic energy Σ (2/5) k_n √R* δ^{5/2} over overlapping pairs."""
    u = 0.0
    for i in range(len(radii)):
        for j in range(i + 1, len(radii)):
            r = float(np.hypot(*min_image(pos[i] - pos[j], box)))
            delta = radii[i] + radii[j] - r
            if delta > 0:
                u += 0.4 * kn * math.sqrt(radii[i] * radii[j] / (radii[i] + radii[j])) * delta**2.5
    return u


def angular_momentum(pos, vel, omega, mass, inertia):
    """Σ m (x × v) + Σ I ω about the origin (positions unwrapped)."""
    return float(np.sum(mass * (pos[:, 0] * vel[:, 1] - pos[:, 1] * vel[:, 0])) + np.sum(inertia * omega))


# --- stress references ---
# Slow, obvious references for jamstress.stress (DESIGN.md §2.5–2.7). Plain loops, no NUFFT.


def stress_eq2(positions, box, ci, cj, force, modes):
    """Seed eq. 2 summed literally over ordered pairs (i, j) and (j, i) of every contact.

    σ̂_αβ(k) = (1/2A) Σ_{i≠j} F_ij^α r_ij^β (e^{−ik·x_i} − e^{−ik·x_j}) / (i k·r_ij), with the
    limit −e^{−ik·x_i} (Taylor series of (1 − e^{iu})/(iu), u = k·r_ij) for small u. Uses the raw
    positions x_j (e^{−ik·x} is periodic on the grid) and the minimum-image r_ij.
    ``modes``: list of integer pairs (n_x, n_y). Returns (2, 2, len(modes)) complex.
    """
    lx, ly = box
    area = lx * ly
    out = np.zeros((2, 2, len(modes)), dtype=complex)
    for p, (nx, ny) in enumerate(modes):
        k = np.array([2 * math.pi * nx / lx, 2 * math.pi * ny / ly])
        for c in range(len(ci)):
            for a, b, f in ((ci[c], cj[c], force[c]), (cj[c], ci[c], -force[c])):
                r = min_image(positions[a] - positions[b], box)
                u = float(k @ r)
                ea = complex(math.cos(k @ positions[a]), -math.sin(k @ positions[a]))
                if abs(u) > 1e-3:
                    eb = complex(math.cos(k @ positions[b]), -math.sin(k @ positions[b]))
                    frac = (ea - eb) / (1j * u)
                else:
                    # (e^{-ik·x_a} − e^{-ik·x_a} e^{iu}) / (iu) = e^{-ik·x_a} (1 − e^{iu}) / (iu)
                    series = -sum((1j * u) ** n / math.factorial(n + 1) for n in range(12))
                    frac = ea * series
                for al in range(2):
                    for be in range(2):
                        out[al, be, p] += f[al] * r[be] * frac / (2 * area)
    return out


def chord_fraction_geometric(a, b, centre, R):
    """Fraction of the segment a→b inside the circle (centre, R), from the foot of the
    perpendicular: distance h to the line, half-chord √(R² − h²), clipped to the segment."""
    a, b, centre = (np.asarray(v, float) for v in (a, b, centre))
    seg = b - a
    length = float(np.hypot(*seg))
    u = seg / length
    t0 = float((centre - a) @ u)
    h2 = float((centre - a) @ (centre - a)) - t0 * t0
    if h2 >= R * R:
        return 0.0
    half = math.sqrt(R * R - h2)
    lo, hi = max(t0 - half, 0.0), min(t0 + half, length)
    return max(hi - lo, 0.0) / length


def circle_average(positions, box, ci, cj, force, centre, R, quantity="pressure"):
    """Circle average of the pressure (or torque) density: loops over contacts and the 9
    periodic images of each segment, x_i → x_i − r_ij."""
    lx, ly = box
    total = 0.0
    for c in range(len(ci)):
        r = min_image(positions[ci[c]] - positions[cj[c]], box)
        f = force[c]
        w = 0.5 * (f @ r) if quantity == "pressure" else -0.5 * (f[0] * r[1] - f[1] * r[0])
        for sx in (-1, 0, 1):
            for sy in (-1, 0, 1):
                a = positions[ci[c]] + np.array([sx * lx, sy * ly])
                total += w * chord_fraction_geometric(a, a - r, centre, R)
    return total / (math.pi * R * R)


def variance_on_grid(positions, box, ci, cj, force, R, g, quantity="pressure"):
    """Variance of the circle average over a g×g lattice of centres (midpoint rule for
    (1/A)∫ (X(R;c) − X̄)² dc). Loops over contacts and images; numpy over the centres."""
    lx, ly = box
    cx, cy = np.meshgrid((np.arange(g) + 0.5) * lx / g, (np.arange(g) + 0.5) * ly / g)
    cen = np.stack([cx.ravel(), cy.ravel()], axis=1)
    vals = np.zeros(cen.shape[0])
    for c in range(len(ci)):
        r = min_image(positions[ci[c]] - positions[cj[c]], box)
        f = force[c]
        w = 0.5 * (f @ r) if quantity == "pressure" else -0.5 * (f[0] * r[1] - f[1] * r[0])
        length = float(np.hypot(*r))
        u = -r / length
        for sx in (-1, 0, 1):
            for sy in (-1, 0, 1):
                a = positions[ci[c]] + np.array([sx * lx, sy * ly])
                t0 = (cen - a) @ u
                h2 = np.einsum("pa,pa->p", cen - a, cen - a) - t0 * t0
                half = np.sqrt(np.maximum(R * R - h2, 0.0))
                frac = np.maximum(np.minimum(t0 + half, length) - np.maximum(t0 - half, 0.0), 0.0) / length
                vals += w * np.where(h2 < R * R, frac, 0.0)
    vals /= math.pi * R * R
    return float(vals.var())


def tukey(t, taper):
    """Tukey window on [0, 1] (taper = 1: Hann; taper = 0: boxcar), 0 outside, written out plainly."""
    if t < 0 or t > 1:
        return 0.0
    if taper == 0:
        return 1.0
    if t < taper / 2:
        return 0.5 * (1 - math.cos(2 * math.pi * t / taper))
    if t > 1 - taper / 2:
        return 0.5 * (1 - math.cos(2 * math.pi * (1 - t) / taper))
    return 1.0


def windowed_segment_sum(starts, vecs, weights, region, taper, n):
    """Σ_c w_c ∫₀¹ W(p) e^{−ik·(p − r₀)} ds, p = start_c + s·vec_c, W(x, y) = tukey(x̂) tukey(ŷ) on the
    region (x0, y0, w, h), k = 2π (n_x/w, n_y/h); scipy.quad per contact, told where W has kinks."""
    from scipy.integrate import quad

    x0, y0, w, h = region
    kx, ky = 2 * math.pi * n[0] / w, 2 * math.pi * n[1] / h
    knots = [0.0, 1.0] if taper in (0, 1) else [0.0, taper / 2, 1 - taper / 2, 1.0]
    total = 0j
    for a, v, wt in zip(starts, vecs, weights):
        brk = []
        for axis, (o, size) in enumerate(((x0, w), (y0, h))):
            for t in knots:
                if v[axis] != 0:
                    s = (o + t * size - a[axis]) / v[axis]
                    if 0 < s < 1:
                        brk.append(s)

        def f(s, part):
            x, y = a[0] + s * v[0], a[1] + s * v[1]
            win = tukey((x - x0) / w, taper) * tukey((y - y0) / h, taper)
            ph = -(kx * (x - x0) + ky * (y - y0))
            return win * (math.cos(ph) if part == 0 else math.sin(ph))

        for part, unit in ((0, 1.0), (1, 1j)):
            val = quad(f, 0, 1, args=(part,), points=sorted(brk) or None, epsabs=1e-14, epsrel=1e-13, limit=400)[0]
            total += wt * unit * val
    return total
