#!/usr/bin/env python3
"""Capsules through a pore network in time: injection, transport, trapping, flow diversion.

    scripts/capsule_network.py run   [network] [capsules] [drive] [--json] [--plot PREFIX]
    scripts/capsule_network.py study [--out docs/img/porous_media] [--json FILE]
    scripts/capsule_network.py query [--map FILE] [--law L]   (ā α β Ca_s per line on stdin)

A population of elastic capsules enters an OpenPNM pore network with the water; each throat
answers from capflow's mobility map (data/mobility_map.csv, the constricted capillary) how much
a passing capsule raises its resistance, for how long, and whether the capsule passes at all;
the pressure field is solved again (OpenPNM StokesFlow) at every time step. The model, its
rules and its outputs are in docs/porous_media.md; `--help` of each command lists the options.

Runs under the project's .venv/bin/python when that exists (numpy, scipy, matplotlib,
openpnm; scripts/setup.sh --test).
"""
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
VENV = os.path.join(ROOT, ".venv", "bin", "python")
if os.path.exists(VENV) and os.path.realpath(sys.prefix) != os.path.realpath(os.path.dirname(os.path.dirname(VENV))):
    os.execv(VENV, [VENV, os.path.abspath(__file__)] + sys.argv[1:])

import argparse  # noqa: E402
import csv  # noqa: E402
import json  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import re  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402

import numpy as np  # noqa: E402
from scipy.interpolate import PchipInterpolator  # noqa: E402

logging.disable(logging.WARNING)   # OpenPNM's warnings about unused labels and the like
warnings.filterwarnings("ignore")
import openpnm as op  # noqa: E402

PROG = "capsule_network.py"
DEFAULT_MAP = os.path.join(ROOT, "data", "mobility_map.csv")
SCENE = "constricted_capillary"
LAWS = ("hooke", "skalak")
REQUIRED_COLUMNS = ["scene", "law", "radius_ratio", "preinflation", "beta", "ca_s", "status", "f",
                    "dp_mean_passage_ratio"]

# The map's capillary (cases/constricted_capillary.toml, the sweep of Table 5.3, data/sweeps/
# table_5_3/sweep.csv): wide radius Rs = 0.5 mm, length 9 Rs, beta = 0.43, mu = 1e-3 Pa s, mean
# inlet speed V = 1e-3 m/s, single-phase pressure drop dPc = 1.2728013829818843 Pa. Its
# dimensionless resistance R_hat = dPc Rs^3 / (mu Q), Q = pi Rs^2 V, scales the map's ratios to
# a throat of wide radius Rs_t: R_map = R_hat mu / Rs_t^3.
MAP_RS, MAP_MU, MAP_V, MAP_DPC = 0.5e-3, 1e-3, 1e-3, 1.2728013829818843
R_HAT = MAP_DPC * MAP_RS / (MAP_MU * math.pi * MAP_V)
# The passage time through the constricted half (L/4 < x < 3L/4) in units of Rs/V: the median of
# the sweep's complete passages (2 x t_passage, 1.758-1.781 over the 9 complete ones).
T_HAT = 1.76


class UserError(Exception):
    """Bad input: printed as one line, exit 2."""


# ---------------------------------------------------------------------------------------------
# the mobility map (the rule of `capflow mobility`; tests/capsule_network.rs checks the numbers)


def number(text):
    try:
        x = float(text)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def read_map(path):
    if not os.path.exists(path):
        raise UserError(f"--map {path}: no such file (data/mobility_map.csv is built by scripts/mobility_map.py)")
    try:
        with open(path, newline="") as fh:
            reader = csv.DictReader(fh)
            header = [h.strip() for h in (reader.fieldnames or [])]
            rows = [{k.strip(): (v or "").strip() for k, v in r.items() if k} for r in reader]
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise UserError(f"--map {path}: cannot read it as CSV ({e})")
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise UserError(f"--map {path}: missing column(s) {', '.join(missing)}; required: {', '.join(REQUIRED_COLUMNS)}"
                        " (optional: f_error)")
    if not rows:
        raise UserError(f"--map {path}: no rows")
    return rows


def key(x):
    return float(f"{x:.12g}")


def pchip_runs(ca, vals, breaks):
    """Runs of consecutive nodes not in `breaks`: (run per node, -1 for none; [PCHIPs per run])."""
    run_of = np.full(ca.size, -1)
    interps = []
    i = 0
    while i < ca.size:
        if breaks[i]:
            i += 1
            continue
        j = i
        while j + 1 < ca.size and not breaks[j + 1]:
            j += 1
        if j > i:
            x = np.log(ca[i:j + 1])
            interps.append([PchipInterpolator(x, v[i:j + 1]) for v in vals])
            run_of[i:j + 1] = len(interps) - 1
        i = j + 1
    return run_of, interps


def tail_exponent(ca, excess, prev, n):
    """p of the tail excess ~ Ca_s^-p from the two highest ok nodes, at least 1."""
    if prev is None or not (excess[prev] > 0 and excess[n] > 0):
        return 1.0
    return max(1.0, math.log(excess[prev] / excess[n]) / math.log(ca[n] / ca[prev]))


class Column:
    """One quantity (f with its error, or m) of one (ā, α) node's column in Ca_s.

    `nodes` are (Ca_s, status, value, error): status "ok" (with a value), "sealed" or "failed"
    (an ok node without this quantity counts as failed for it). Between two ok nodes that are
    neighbours in the full column: PCHIP in ln Ca_s over their run of consecutive ok nodes
    (`capflow mobility`'s rule); across failed nodes: the PCHIP of the column without them;
    the error linear in ln Ca_s; next to a sealed node: sealed, with the nearest ok node's
    values; below the column: the lowest node's; above the highest ok node N: the excess
    (1/f - 1, or m - 1) decays as (Ca_s/Ca_N)^-p (p >= 1 from the two highest ok nodes), the
    error keeps N's relative error."""

    def __init__(self, nodes, where, kind):
        self.kind = kind
        full = sorted(nodes, key=lambda n: n[0])
        ca_full = np.array([n[0] for n in full])
        if np.unique(ca_full).size != ca_full.size:
            raise UserError(f"{where}: two nodes at the same Ca_s")
        status = [n[1] if not (n[1] == "ok" and n[2] is None) else "failed" for n in full]
        v_full = np.array([n[2] if st == "ok" else np.nan for n, st in zip(full, status)])
        e_full = np.array([(n[3] or 0.0) if st == "ok" else np.nan for n, st in zip(full, status)])
        self.index = np.array([k for k, st in enumerate(status) if st != "failed"], dtype=int)
        if self.index.size == 0 or not any(st == "ok" for st in status):
            raise UserError(f"{where}: no ok node with {'f' if kind == 'f' else 'dp_mean_passage_ratio'}")
        self.ca, self.v, self.e = ca_full[self.index], v_full[self.index], e_full[self.index]
        self.sealed = np.array([status[k] == "sealed" for k in self.index], dtype=bool)
        self.ok = np.flatnonzero(~self.sealed)
        strict_full, self.strict = pchip_runs(ca_full, (v_full,), np.array([st != "ok" for st in status]))
        self.strict_of = strict_full[self.index]
        self.loose_of, self.loose = pchip_runs(self.ca, (self.v,), self.sealed)
        n = self.ok[-1]
        prev = self.ok[-2] if self.ok.size > 1 else None
        ex = self.excess(self.v)
        self.tail = (self.ca[n], ex[n], tail_exponent(self.ca, ex, prev, n), self.e[n] / self.v[n])

    def excess(self, v):
        return 1.0 / v - 1.0 if self.kind == "f" else v - 1.0

    def from_excess(self, x):
        return 1.0 / (1.0 + x) if self.kind == "f" else 1.0 + x

    def nearest_ok(self, ca):
        d = np.abs(np.log(ca)[:, None] - np.log(self.ca[self.ok])[None, :])
        return self.ok[np.argmin(d, axis=1)]

    def __call__(self, ca):
        ca = np.asarray(ca, dtype=float)
        v, e = np.empty_like(ca), np.empty_like(ca)
        sealed = np.zeros(ca.shape, dtype=bool)
        n_last = self.ca.size - 1
        below, above = ca < self.ca[0], ca > self.ca[-1]
        within = ~below & ~above
        i = np.clip(np.searchsorted(self.ca, ca, side="right") - 1, 0, n_last)
        on_node = within & (ca == self.ca[i])
        j = np.minimum(i + 1, n_last)
        between = within & ~on_node
        sealed[below] = self.sealed[0]
        sealed[on_node] = self.sealed[i[on_node]]
        sealed[between] = self.sealed[i[between]] | self.sealed[j[between]]
        near = sealed | below
        if near.any():
            k = self.nearest_ok(ca[near])
            v[near], e[near] = self.v[k], self.e[k]
        node_ok = on_node & ~sealed
        v[node_ok], e[node_ok] = self.v[i[node_ok]], self.e[i[node_ok]]
        interp = between & ~sealed
        neighbours = self.index[j] == self.index[i] + 1
        for runs, run_of, use in ((self.strict, self.strict_of, neighbours), (self.loose, self.loose_of, ~neighbours)):
            for r, (pv,) in enumerate(runs):
                sel = interp & use & (run_of[i] == r)
                v[sel] = pv(np.log(ca[sel]))
        if interp.any():
            x0, x1 = np.log(self.ca[i[interp]]), np.log(self.ca[j[interp]])
            t = (np.log(ca[interp]) - x0) / (x1 - x0)
            e[interp] = (1.0 - t) * self.e[i[interp]] + t * self.e[j[interp]]
        if above.any():
            ca_n, ex, p, rel = self.tail
            v[above] = self.from_excess(ex * (ca[above] / ca_n) ** -p)
            e[above] = rel * v[above]
        return v, e, sealed


class Corner:
    """One (ā, α) node: f (with f_error) and m = dp_mean_passage_ratio, each its own Column."""

    def __init__(self, nodes, where):
        self.f = Column([(n[0], n[1], n[3], n[4]) for n in nodes], where, "f")
        self.m = Column([(n[0], n[1], n[2], None) for n in nodes], where, "m")

    def __call__(self, ca):
        f, e, sf = self.f(ca)
        m, _, sm = self.m(ca)
        return m, f, e, sf | sm


class MobilityMap:
    """The constricted capillary's map of one law: corners over (ā, α), its one β."""

    def __init__(self, path, law):
        rows = read_map(path)
        self.source, self.law = path, law
        laws = sorted({r["law"] for r in rows if r["scene"] == SCENE})
        if not laws:
            have = sorted({r["scene"] for r in rows})
            raise UserError(f"--map {path}: no rows of scene {SCENE} (the map has {', '.join(have)}); the network"
                            " needs the axisymmetric capillary")
        if law not in laws:
            raise UserError(f"--law {law}: not in the map; allowed: {', '.join(laws)}")
        mine = [r for r in rows if r["scene"] == SCENE and r["law"] == law]
        try:
            self.betas = sorted({key(float(r["beta"])) for r in mine})
        except ValueError as e:
            raise UserError(f"--map {path}: column beta: {e}")
        if len(self.betas) != 1:
            raise UserError(f"--map {path}: {SCENE}/{law} has beta {self.betas}; this model takes a map of one beta")
        self.beta = self.betas[0]
        nodes = {}
        self.counts = {s: 0 for s in ("ok", "sealed", "failed")}
        for n, r in enumerate(mine):
            try:
                c = (key(float(r["radius_ratio"])), key(float(r["preinflation"])))
                ca = float(r["ca_s"])
            except ValueError as e:
                raise UserError(f"--map {path}: row {n + 2} of {law}: {e}")
            status = r["status"]
            m, f, err = number(r["dp_mean_passage_ratio"]), number(r["f"]), number(r.get("f_error", ""))
            if status not in ("ok", "sealed", "failed", "pending", "excluded"):
                raise UserError(f"--map {path}: status {status!r}; allowed: ok, sealed, failed, pending, excluded")
            if status in ("pending", "excluded") or (status == "ok" and f is None):
                status = "failed"
            self.counts[status] += 1
            nodes.setdefault(c, []).append((ca, status, m, f, err))
        self.radius_ratios = np.array(sorted({c[0] for c in nodes}))
        self.preinflations = np.array(sorted({c[1] for c in nodes}))
        self.nodes, self.corners = nodes, {}
        ok_ca = [n[0] for ns in nodes.values() for n in ns if n[1] == "ok"]
        if not ok_ca:
            raise UserError(f"--map {path}: {SCENE}/{law} has no ok node with f and dp_mean_passage_ratio")
        self.ca_range = (min(ok_ca), max(ok_ca))

    def corner(self, a, alpha):
        c = (a, alpha)
        if c not in self.corners:
            where = f"--map {self.source}: {SCENE}/{self.law} at radius_ratio {a}, preinflation {alpha}"
            if c not in self.nodes:
                raise UserError(f"{where}: missing from the grid")
            self.corners[c] = Corner(self.nodes[c], where)
        return self.corners[c]

    def check_alpha(self, alpha):
        p = self.preinflations
        if p.size == 1:
            if abs(alpha - p[0]) > 1e-9 * max(1.0, abs(p[0])):
                raise UserError(f"--preinflation {alpha}: allowed {p[0]} only (the map's one preinflation)")
        elif not p[0] <= alpha <= p[-1]:
            raise UserError(f"--preinflation {alpha}: outside the map; allowed [{p[0]}, {p[-1]}]")

    def alpha_weights(self, alpha):
        self.check_alpha(alpha)
        p = self.preinflations
        if p.size == 1:
            return {p[0]: 1.0}
        w = {q: float(np.interp(alpha, p, (p == q).astype(float))) for q in p}
        return {q: v for q, v in w.items() if v > 0}

    def raw(self, abar, alpha, ca):
        """(m, f, f_error, sealed) with ā clipped to the map's range (no ramp), β the map's."""
        abar = np.asarray(abar, dtype=float)
        ca = np.asarray(ca, dtype=float)
        A = self.radius_ratios
        x = np.clip(abar, A[0], A[-1])
        m_ex, f_bl, e_bl, vote = (np.zeros_like(abar) for _ in range(4))
        for q, wq in self.alpha_weights(alpha).items():
            for a in A:
                w = wq * (np.interp(x, A, (A == a).astype(float)) if A.size > 1 else np.ones_like(x))
                sel = w > 0
                if not sel.any():
                    continue
                mc, fc, ec, sc = self.corner(a, q)(ca[sel])
                m_ex[sel] += w[sel] * mc
                f_bl[sel] += w[sel] * fc
                e_bl[sel] += w[sel] * ec
                vote[sel] += w[sel] * sc
        return m_ex, f_bl, e_bl, vote >= 0.5


# ---------------------------------------------------------------------------------------------
# the network


RADIUS_CLIP = 0.45   # largest pore radius, relative to the spacing


def conduit_models(pn):
    pn.add_model(propname="throat.conduit_lengths", model=op.models.geometry.conduit_lengths.spheres_and_cylinders)
    pn.add_model(propname="throat.hydraulic_size_factors",
                 model=op.models.geometry.hydraulic_size_factors.spheres_and_cylinders)
    pn.regenerate_models()


def layered_network(shape, spacing, r_high, r_low, sigma, low_fraction, beta0, seed):
    """A cubic lattice (flow along x), the pores with z below low_fraction of the height in the
    low-permeability layer. Throat radii lognormal (median r_high, or r_low in and into the low
    layer; log standard deviation sigma, clipped at 3 sigma), drawn as one field of the high
    layer scaled by r_low/r_high where low; pore radius = max(r_t of its throats in the
    high-layer field)/beta0, the low layer's pores then scaled by the one factor that gives
    both layers the same porosity (pore spheres plus throat cylinders over the pores' cells)."""
    pn = op.network.Cubic(shape=list(shape), spacing=spacing)
    rng = np.random.default_rng(seed)
    r_max = RADIUS_CLIP * beta0 * spacing
    r = rng.lognormal(mean=math.log(r_high), sigma=sigma, size=pn.Nt) if sigma > 0 else np.full(pn.Nt, r_high)
    r = np.clip(r, r_high * math.exp(-3 * sigma), min(r_high * math.exp(3 * sigma), r_max))
    nz = shape[2]
    z = pn.coords[:, 2]
    n_low = int(round(low_fraction * nz))
    low = z < (n_low * spacing) - 1e-12 * spacing if r_low is not None else np.zeros(pn.Np, bool)
    rp = np.zeros(pn.Np)
    np.maximum.at(rp, pn.conns[:, 0], r)
    np.maximum.at(rp, pn.conns[:, 1], r)
    rp /= beta0
    t_low = low[pn.conns].any(axis=1)
    rt = r.copy()
    if r_low is not None:
        rt[t_low] *= r_low / r_high
    pn["throat.diameter"] = 2 * rt
    pn["pore.diameter"] = 2 * rp
    pn["pore.low"] = low
    pn["throat.low"] = t_low & low[pn.conns].all(axis=1)
    pn["throat.interface"] = t_low & ~low[pn.conns].all(axis=1)
    conduit_models(pn)
    if r_low is not None and low.any() and (~low).any():
        def porosity(mask_p, mask_t):
            vp = 4 / 3 * math.pi * (pn["pore.diameter"][mask_p] / 2) ** 3
            lt = pn["throat.conduit_lengths"][:, 1]
            vt = math.pi * (pn["throat.diameter"] / 2) ** 2 * lt
            return (vp.sum() + vt[mask_t].sum() + 0.5 * vt[pn["throat.interface"]].sum()) / (mask_p.sum() * spacing ** 3)
        high_t = ~t_low
        target = porosity(~low, high_t)
        base = rp[low].copy()
        lo_s = float(np.max(rt[t_low] * 1.0001 / np.minimum.reduce([rp[pn.conns[t_low, 0]], rp[pn.conns[t_low, 1]]])))
        lo_s = max(lo_s, 0.2)
        hi_s = RADIUS_CLIP * spacing / base.max()

        def set_scale(s):
            d = pn["pore.diameter"].copy()
            d[low] = 2 * base * s
            pn["pore.diameter"] = d
            pn.regenerate_models()
            return porosity(low, pn["throat.low"]) - target
        a, b = lo_s, hi_s
        fa, fb = set_scale(a), set_scale(b)
        if fa * fb > 0:
            s = a if abs(fa) < abs(fb) else b
            set_scale(s)
        else:
            for _ in range(60):
                mid = 0.5 * (a + b)
                fm = set_scale(mid)
                if fa * fm <= 0:
                    b, fb = mid, fm
                else:
                    a, fa = mid, fm
                if b - a < 1e-10:
                    break
            set_scale(0.5 * (a + b))
    pn["pore.inlet"] = pn["pore.xmin"].copy()
    pn["pore.outlet"] = pn["pore.xmax"].copy()
    pn.settings_axis = 0
    return pn


def face_pores(pn, axis):
    """Inlet and outlet pores along `axis`: the labels {x,y,z}min/max (OpenPNM's generators) or
    left/right, else the pores within half the median throat spacing of the extreme coordinates."""
    name = "xyz"[axis]
    for lo, hi in ((f"pore.{name}min", f"pore.{name}max"), ("pore.left", "pore.right")):
        if lo in pn and hi in pn and np.any(pn[lo]) and np.any(pn[hi]):
            return np.asarray(pn[lo], bool), np.asarray(pn[hi], bool)
    c = pn.coords[:, axis]
    d = np.linalg.norm(pn.coords[pn.conns[:, 0]] - pn.coords[pn.conns[:, 1]], axis=1)
    tol = 0.5 * float(np.median(d))
    return c <= c.min() + tol, c >= c.max() - tol


def load_network(path, axis):
    """A user's network through openpnm.io: .csv (network_to_csv's layout), .mat (a PoreSpy/SNOW
    extraction saved by scipy.io.savemat), or a Statoil prefix DIR/NAME (NAME_node1.dat ...).
    Needs pore.coords, throat.conns and pore and throat diameters (pore.diameter or
    pore.inscribed_diameter/equivalent_diameter; likewise for throats)."""
    try:
        if path.endswith(".csv"):
            if not os.path.exists(path):
                raise UserError(f"--network {path}: no such file")
            pn = op.io.network_from_csv(path)
        elif path.endswith(".mat"):
            if not os.path.exists(path):
                raise UserError(f"--network {path}: no such file")
            from scipy.io import loadmat
            raw = loadmat(path, squeeze_me=True)
            d = {k.replace("__", "."): v for k, v in raw.items() if not k.startswith("_")}
            for k in list(d):
                if k.startswith("throat.conns") or k.startswith("pore.coords"):
                    d[k] = np.atleast_2d(d[k])
            low = d.pop("pore.low", None)
            pn = op.io.network_from_porespy(d)
            if low is not None and np.size(low) == pn.Np:
                pn["pore.low"] = np.asarray(low, bool).ravel()
        elif os.path.exists(path + "_node1.dat"):
            pn = op.io.network_from_statoil(path=os.path.dirname(path) or ".", prefix=os.path.basename(path))
        else:
            raise UserError(f"--network {path}: allowed a .csv file, a .mat file or a Statoil prefix (PREFIX_node1.dat)")
    except UserError:
        raise
    except Exception as e:  # a malformed file: OpenPNM's own exception types vary
        raise UserError(f"--network {path}: cannot import it ({type(e).__name__}: {e}); required: pore.coords, "
                        "throat.conns and pore and throat diameters (.csv as op.io.network_to_csv writes it, .mat in "
                        "PoreSpy's layout, or a Statoil prefix)")
    for prop, alts in (("pore.diameter", ("pore.inscribed_diameter", "pore.equivalent_diameter")),
                       ("throat.diameter", ("throat.inscribed_diameter", "throat.equivalent_diameter"))):
        if prop not in pn:
            for a in alts:
                if a in pn:
                    pn[prop] = np.asarray(pn[a], float)
                    break
            else:
                raise UserError(f"--network {path}: no {prop} (nor {', '.join(alts)})")
    dp_, dt_ = np.asarray(pn["pore.diameter"], float), np.asarray(pn["throat.diameter"], float)
    if not (np.all(np.isfinite(dp_)) and np.all(dp_ > 0)):
        raise UserError(f"--network {path}: pore.diameter must be > 0 everywhere (min {np.nanmin(dp_):g})")
    if not (np.all(np.isfinite(dt_)) and np.all(dt_ > 0)):
        raise UserError(f"--network {path}: throat.diameter must be > 0 everywhere (min {np.nanmin(dt_):g})")
    # spheres and cylinders need throats narrower than their pores: clip, and count
    narrow = 0.99 * np.minimum(dp_[pn.conns[:, 0]], dp_[pn.conns[:, 1]])
    clipped = int(np.sum(dt_ > narrow))
    pn["throat.diameter"] = np.minimum(dt_, narrow)
    conduit_models(pn)
    inlet, outlet = face_pores(pn, axis)
    if not inlet.any() or not outlet.any() or np.any(inlet & outlet):
        raise UserError(f"--network {path}: no separate inlet and outlet faces along --axis {'xyz'[axis]}")
    pn["pore.inlet"], pn["pore.outlet"] = inlet, outlet
    if "pore.low" not in pn:
        pn["pore.low"] = np.zeros(pn.Np, bool)
    pn["pore.low"] = np.asarray(pn["pore.low"], bool)
    pn.settings_axis = axis
    return pn, clipped


def save_network(pn, path):
    keep = {k: pn[k] for k in ("pore.coords", "throat.conns", "pore.diameter", "throat.diameter", "pore.low",
                                "pore.inlet", "pore.outlet")}
    net = op.network.Network(coords=keep["pore.coords"], conns=keep["throat.conns"])
    for k in ("pore.diameter", "throat.diameter", "pore.low"):
        net[k] = keep[k]
    net["pore.xmin"], net["pore.xmax"] = keep["pore.inlet"], keep["pore.outlet"]
    if path.endswith(".mat"):
        # the layout of a PoreSpy extraction (keys with "." written as "__"), read back by --network
        from scipy.io import savemat
        savemat(path, {"pore__coords": keep["pore.coords"], "throat__conns": keep["throat.conns"],
                       "pore__inscribed_diameter": keep["pore.diameter"],
                       "throat__inscribed_diameter": keep["throat.diameter"],
                       "pore__low": keep["pore.low"].astype(np.uint8)})
        return
    base = path[:-4] if path.endswith(".csv") else path
    op.io.network_to_csv(network=net, filename=base)


class AmgCG(op.solvers.DirectSolver):
    """CG preconditioned by smoothed-aggregation AMG (pyamg, installed with OpenPNM), on the
    symmetric system of the free pores: StokesFlow's rows of the fixed-pressure pores (a lone
    diagonal) are eliminated into the right-hand side; warm-started from the last pressures."""

    def __init__(self, tol=1e-13):
        super().__init__()
        self.tol = tol

    def solve(self, A, b, **kwargs):
        import pyamg
        A = A.tocsr()
        d = A.diagonal()
        nnz = np.diff(A.indptr)
        fixed = (nnz == 1) & (d != 0)
        free = ~fixed
        x = np.zeros_like(b, dtype=float)
        x[fixed] = b[fixed] / d[fixed]
        Aff = A[free][:, free]
        rhs = b[free] - A[free][:, fixed] @ x[fixed]
        sgn = 1.0 if Aff.diagonal().mean() > 0 else -1.0
        Aff, rhs = sgn * Aff, sgn * rhs
        x0 = kwargs.get("x0")
        ml = pyamg.smoothed_aggregation_solver(Aff, symmetry="symmetric")
        y = ml.solve(rhs, x0=None if x0 is None else x0[free], tol=self.tol, accel="cg", maxiter=500)
        x[free] = y
        return x, 0


class Flow:
    """The network's liquid, its single-phase conductances g0 and StokesFlow at unit dP."""

    def __init__(self, pn, mu, solver):
        self.pn, self.mu = pn, mu
        self.phase = op.phase.Phase(network=pn)
        self.phase["pore.viscosity"] = mu
        self.phase["throat.viscosity"] = mu
        self.phase.add_model(propname="throat.hydraulic_conductance",
                             model=op.models.physics.hydraulic_conductance.hagen_poiseuille)
        self.phase.regenerate_models()
        self.g0 = np.array(self.phase["throat.hydraulic_conductance"], float)
        self.sf = op.algorithms.StokesFlow(network=pn, phase=self.phase)
        self.inlet, self.outlet = np.flatnonzero(pn["pore.inlet"]), np.flatnonzero(pn["pore.outlet"])
        self.sf.set_value_BC(pores=self.inlet, values=1.0)
        self.sf.set_value_BC(pores=self.outlet, values=0.0)
        inl = np.asarray(pn["pore.inlet"], bool)
        self.in0 = inl[pn.conns[:, 0]] & ~inl[pn.conns[:, 1]]
        self.in1 = inl[pn.conns[:, 1]] & ~inl[pn.conns[:, 0]]
        if solver == "auto":
            solver = "direct" if pn.Np <= 3000 else "cg"
        self.solver_name = solver
        self.solver = op.solvers.ScipySpsolve() if solver == "direct" else AmgCG(tol=1e-13)
        self.p = None
        self.solves = 0
        self.solve_s = 0.0

    def solve(self, g):
        """Pressures at dP = 1 Pa (inlet 1, outlet 0), signed throat flows (conns[:,0] -> [:,1])
        and the total flow."""
        t0 = time.perf_counter()
        self.phase["throat.hydraulic_conductance"] = g
        if self.solver_name == "cg":
            # StokesFlow's system, solved once (its run() iterates an iterative solver to its own
            # convergence test, which this linear problem does not need)
            self.sf._update_A_and_b()
            p, _ = self.solver.solve(self.sf.A, self.sf.b, x0=self.p)
        else:
            self.sf.run(solver=self.solver)
            p = np.array(self.sf["pore.pressure"], float)
        self.p = p
        c = self.pn.conns
        q_t = g * (p[c[:, 0]] - p[c[:, 1]])
        # the inflow: what leaves the inlet pores through throats to free pores
        q = float(np.sum(q_t[self.in0]) - np.sum(q_t[self.in1]))
        self.solves += 1
        self.solve_s += time.perf_counter() - t0
        return p, q_t, abs(q)


# ---------------------------------------------------------------------------------------------
# the passage profile: the extra resistance of a capsule over its passage, mean m - 1, peak 1/f - 1


def profile_shape(m, f):
    """Breakpoints (a, b, c, d) and height k of the normalised passage profile s(u), u in [0, 1]:
    mean 1, peak k = (1/f - 1)/(m - 1) (at least 1): a trapezoid for k <= 2, a tent for k > 2."""
    em = m - 1.0
    ef = 1.0 / f - 1.0
    k = np.where(em > 0, np.maximum(1.0, ef / np.where(em > 0, em, 1.0)), 1.0)
    h = 1.0 - 1.0 / k
    trap = k <= 2.0
    w = 2.0 / k
    a = np.where(trap, 0.0, 0.5 - w / 2)
    b = np.where(trap, h, 0.5)
    c = np.where(trap, 1.0 - h, 0.5)
    d = np.where(trap, 1.0, 0.5 + w / 2)
    return a, b, c, d, k


def profile_integral(u, a, b, c, d, k):
    """S(u) = integral of the profile from 0 to u (S(1) = 1)."""
    u = np.clip(u, 0.0, 1.0)
    r1 = np.maximum(b - a, 1e-300)
    r2 = np.maximum(d - c, 1e-300)
    s_b = k * (b - a) / 2
    s_c = s_b + k * (c - b)
    out = np.where(u <= a, 0.0,
          np.where(u <= b, k * (u - a) ** 2 / (2 * r1),
          np.where(u <= c, s_b + k * (u - b),
          np.where(u <= d, s_c + k * ((d - c) / 2 - (d - u) ** 2 / (2 * r2)), 1.0))))
    return out


# ---------------------------------------------------------------------------------------------
# the simulation

# capsule states
NEW, IN_PORE, IN_THROAT, HELD, PRODUCED = 0, 1, 2, 3, 4
RULES = ("map", "free", "ramp", "soft_tail", "beta_nearest", "tracer", "hold", "refuse", "pass_clamped",
         "released")


class Capsules:
    """Struct of arrays, grown on demand."""
    FIELDS = {"state": np.int8, "pore": np.int64, "throat": np.int64, "down": np.int64, "radius": float,
              "elapsed": float, "stay": float, "t0": float, "tpass": float, "ext": float, "budget": float,
              "pa": float, "pb": float, "pc": float, "pd": float, "pk": float, "p_entry": float,
              "q_ref": float, "refused": np.int64, "blocks": np.int8}

    def __init__(self, n=1024):
        self.n = 0
        for k, t in self.FIELDS.items():
            setattr(self, k, np.zeros(n, dtype=t))

    def grow(self, extra):
        need = self.n + extra
        cap = self.state.size
        if need > cap:
            new = max(need, 2 * cap)
            for k in self.FIELDS:
                old = getattr(self, k)
                arr = np.zeros(new, dtype=old.dtype)
                arr[:cap] = old
                setattr(self, k, arr)
        idx = np.arange(self.n, need)
        self.n = need
        return idx


class Model:
    def __init__(self, args, mmap, pn, clipped=0):
        self.a, self.mmap, self.pn = args, mmap, pn
        self.clipped = clipped
        self.flow = Flow(pn, args.viscosity, args.solver)
        g0 = self.flow.g0
        c = pn.conns
        self.r_t = pn["throat.diameter"] / 2
        r_p = pn["pore.diameter"] / 2
        self.beta_own = self.r_t / np.minimum(r_p[c[:, 0]], r_p[c[:, 1]])
        self.beta_out = np.abs(self.beta_own - mmap.beta) > 1e-9 * mmap.beta
        # the map's capillary with the throat's neck: Rs = r_t / beta_map
        self.rs = self.r_t / mmap.beta
        self.r_map = R_HAT * args.viscosity / self.rs ** 3
        z = np.bincount(c.ravel(), minlength=pn.Np)
        share = 4.0 / 3.0 * math.pi * r_p ** 3 / np.maximum(z, 1)
        self.v_conduit = math.pi * self.r_t ** 2 * pn["throat.conduit_lengths"][:, 1] + share[c].sum(axis=1)
        self.pore_volume = float(4.0 / 3.0 * math.pi * np.sum(r_p ** 3)
                                 + np.sum(math.pi * self.r_t ** 2 * pn["throat.conduit_lengths"][:, 1]))
        # incidence (pore -> its throats), for routing
        order = np.argsort(np.concatenate([c[:, 0], c[:, 1]]), kind="stable")
        inc_t = np.concatenate([np.arange(pn.Nt), np.arange(pn.Nt)])[order]
        inc_sign = np.concatenate([np.ones(pn.Nt), -np.ones(pn.Nt)])[order]
        self.inc_t, self.inc_sign = inc_t, inc_sign
        self.inc_ptr = np.concatenate([[0], np.cumsum(z)])
        self.outlet = np.asarray(pn["pore.outlet"], bool)
        self.inlet_idx = np.flatnonzero(pn["pore.inlet"])
        self.low_p = np.asarray(pn["pore.low"], bool)
        self.layered = bool(self.low_p.any() and (~self.low_p).any())
        self.low_t = self.low_p[c].all(axis=1)
        self.high_t = (~self.low_p[c]).all(axis=1)
        self.rng = np.random.default_rng(args.seed)
        self.caps = Capsules()
        self.rule_capsules = {r: 0 for r in RULES}
        self.rule_throats = {r: np.zeros(pn.Nt, bool) for r in RULES}
        self.sign = 0.0   # map error band: -1, 0, +1 (more blocking)
        self.queued = 0
        self.queued_throats = np.zeros(pn.Nt, bool)

    # --- the map at throat entry
    def entry(self, abar, ca, beta_out, gs_zero):
        """Per capsule: rule name, m, f (with the band's sign applied), sealed-or-outside flag."""
        mm = self.mmap
        A = mm.radius_ratios
        lo, hi = mm.ca_range
        n = abar.size
        m, f, e, sealed = mm.raw(abar, self.a.preinflation, np.maximum(ca, 1e-300))
        if self.sign != 0.0:
            rel = np.where(f > 0, e / f, 0.0)
            m = 1.0 + (m - 1.0) * np.maximum(0.0, 1.0 + self.sign * rel)
            f = 1.0 / (1.0 + (1.0 / f - 1.0) * np.maximum(0.0, 1.0 + self.sign * rel))
        rule = np.full(n, "map", dtype=object)
        outside = sealed | (abar > A[-1] * (1 + 1e-12)) | (ca < lo * (1 - 1e-12))
        if self.a.beta_outside == "hold":
            outside |= beta_out
        below = abar < A[0]
        if self.a.below_map == "free" or A[0] <= 1.0:
            scale = np.where(below, 0.0, 1.0)
        else:
            scale = np.where(below, np.clip((abar - 1.0) / (A[0] - 1.0), 0.0, 1.0), 1.0)
        m = 1.0 + scale * (m - 1.0)
        f = 1.0 / (1.0 + scale * (1.0 / f - 1.0))
        rule[(ca > hi) & ~outside] = "soft_tail"
        rule[below & (abar > 1.0)] = "ramp"
        rule[abar <= 1.0] = "free"
        outside &= abar >= A[0]
        rule[outside] = self.a.outside if self.a.outside != "pass" else "pass_clamped"
        if gs_zero:
            rule[:] = "tracer"
            outside[:] = False
        free = (rule == "free") | (rule == "tracer")
        m = np.where(free, 1.0, m)
        f = np.where(free, 1.0, f)
        return rule, m, f, outside & ~gs_zero

    def run(self):
        a, caps, pn = self.a, self.caps, self.pn
        g0 = self.flow.g0
        conns = pn.conns
        _, q_t0, q_unit0 = self.flow.solve(g0)
        self.q_unit0 = q_unit0
        if a.drive == "rate":
            q_target = a.rate
            dp0 = q_target / q_unit0
        else:
            dp0 = a.pressure
            q_target = None
        q0 = q_unit0 * dp0
        pv_time = self.pore_volume / q0
        dt = a.dt if a.dt else a.dt_pv * pv_time
        t_inject = a.inject_pv * pv_time
        t_end = (a.inject_pv + a.flush_pv) * pv_time
        # the number concentration: capsules per m^3 of injected water
        conc = a.concentration if a.capsules is None else a.capsules / (a.inject_pv * self.pore_volume)
        gs_zero = a.modulus == 0.0
        extra = np.zeros(pn.Nt)          # extra resistance integral over the last step, per throat
        prev_dt = dt
        v_in = 0.0
        injected = 0
        t = 0.0
        hist = []
        step = 0
        v_inj = a.inject_pv * self.pore_volume
        v_end = (a.inject_pv + a.flush_pv) * self.pore_volume
        v_tot = 0.0
        # at most 50x the steps of the constant rate: a constant-pressure run whose flow the
        # capsules nearly stop ends there (summary "stopped")
        max_steps = 50 * int(math.ceil(t_end / dt - 1e-9)) + 10
        self.stopped = False
        # the throats' state at the start (single-phase flow), for the plain output
        self.initial = self.throat_census(q_t0 * dp0, conc)
        t_start = time.perf_counter()
        while v_tot < v_end * (1 - 1e-12):
            if step >= max_steps:
                self.stopped = True
                break
            held_mask = np.zeros(pn.Nt, bool)
            hc = caps.state[:caps.n] == HELD
            held_mask[caps.throat[:caps.n][hc]] = True
            g = g0 / (1.0 + g0 * extra / prev_dt)
            g = np.where(held_mask, a.held_conductance * g0, g)
            _, qu_t, qu = self.flow.solve(g)
            scale = q_target / qu if a.drive == "rate" else dp0
            q_t = qu_t * scale
            dp_net = scale
            q_tot = qu * scale
            dt_s = min(dt, (v_end - v_tot) / q_tot)
            if v_end - v_tot - q_tot * dt_s < 1e-9 * v_end:
                dt_s = (v_end - v_tot) / q_tot
            # release held capsules whose throat now carries their entry pressure
            dpt = np.abs(qu_t / g) * scale
            if hc.any():
                hidx = np.flatnonzero(hc)
                rel = dpt[caps.throat[hidx]] >= caps.p_entry[hidx]
                for i in hidx[rel]:
                    self.rule_capsules["released"] += 1
                    self.rule_throats["released"][caps.throat[i]] = True
                caps.state[hidx[rel]] = IN_THROAT
                caps.elapsed[hidx[rel]] = 0.0
            # injection: the k-th capsule at injected volume (k - 1/2)/C
            inj = max(0.0, min(q_tot * dt_s, v_inj - v_in))
            if v_inj - v_in - inj < 1e-9 * v_inj:
                inj = max(0.0, v_inj - v_in)
            v_next = v_in + inj
            n_new = int(math.floor(conc * v_next + 0.5)) - int(math.floor(conc * v_in + 0.5))
            if a.capsules is not None:
                n_new = min(n_new, a.capsules - injected)
            budget_new = None
            if n_new > 0:
                idx = caps.grow(n_new)
                inflow = np.zeros(pn.Np)
                # an inlet pore's inflow: what leaves it through its throats
                np.add.at(inflow, conns[:, 0], np.maximum(q_t, 0))
                np.add.at(inflow, conns[:, 1], np.maximum(-q_t, 0))
                w = inflow[self.inlet_idx]
                w = w / w.sum()
                caps.pore[idx] = self.inlet_idx[self.rng.choice(w.size, size=n_new, p=w)]
                caps.state[idx] = IN_PORE
                caps.radius[idx] = (a.capsule_radius * np.exp(a.capsule_sigma * self.rng.standard_normal(n_new))
                                    if a.capsule_sigma > 0 else a.capsule_radius)
                caps.refused[idx] = -1
                # arrival within the step: uniform over the part of the step that injects
                frac = inj / (q_tot * dt_s)
                budget_new = dt_s * (1.0 - frac * self.rng.random(n_new))
                injected += n_new
            v_in = v_next
            st = caps.state[:caps.n]
            caps.budget[:caps.n] = np.where((st == IN_PORE) | (st == IN_THROAT), dt_s, 0.0)
            if budget_new is not None:
                caps.budget[idx] = budget_new
            extra = np.zeros(pn.Nt)
            prev_dt = dt_s
            produced_step = self.advance(q_t, dpt, extra, gs_zero, t + dt_s)
            t += dt_s
            step += 1
            st = caps.state[:caps.n]
            produced = int(np.sum(st == PRODUCED))
            held_t = int(np.sum(st == HELD))
            waiting = int(np.sum((st == IN_PORE) & (caps.refused[:caps.n] >= 0)))
            transit = int(np.sum((st == IN_PORE) | (st == IN_THROAT))) - waiting
            assert injected == produced + held_t + waiting + transit == caps.n, "capsule count"
            v_tot += q_tot * dt_s
            row = {"t": t, "pv": v_tot / self.pore_volume,
                   "dp": dp_net, "q": q_tot, "k_over_k0": qu / q_unit0,
                   "injected": injected, "produced": produced, "held": held_t + waiting,
                   "held_in_throats": held_t, "held_in_pores": waiting, "in_transit": transit,
                   "produced_step": produced_step,
                   "c_out_over_c_in": (produced_step / (q_tot * dt_s) / conc) if conc > 0 else 0.0}
            if self.layered:
                row["flow_low"] = self.outlet_split(q_t)
                ht = caps.throat[:caps.n][st == HELD]
                row["held_low"] = int(np.sum(self.low_t[ht]))
                row["held_high"] = int(np.sum(self.high_t[ht]))
                row["held_interface"] = int(ht.size - row["held_low"] - row["held_high"])
            hist.append(row)
        self.wall_s = time.perf_counter() - t_start
        self.dt, self.pv_time, self.conc, self.q0, self.dp0 = dt, pv_time, conc, q0, dp0
        self.hist = hist
        return hist

    def injected_volume(self, t, q_tot, hist):
        prev_t = hist[-1]["t"] if hist else 0.0
        prev_v = hist[-1]["pv"] * self.pore_volume if hist else 0.0
        return prev_v + q_tot * (t - prev_t)

    def outlet_split(self, q_t):
        """The fraction of the flow that reaches the outlet face through low-layer pores."""
        c = self.pn.conns
        into = np.zeros(self.pn.Np)
        np.add.at(into, c[:, 1], np.maximum(q_t, 0))
        np.add.at(into, c[:, 0], np.maximum(-q_t, 0))
        out = into[self.outlet]
        tot = out.sum()
        return float(out[self.low_p[self.outlet]].sum() / tot) if tot > 0 else 0.0

    def throat_census(self, q_t, conc):
        """Fractions of the throats with flow outside the map for the population's median
        capsule, at the single-phase flow; Re and Ca_s ranges."""
        a, mm = self.a, self.mmap
        flowing = np.abs(q_t) > 1e-12 * np.abs(q_t).max()
        v = np.abs(q_t) / (math.pi * self.rs ** 2)
        ca = a.viscosity * v / a.modulus if a.modulus > 0 else np.full(v.shape, np.inf)
        abar = a.capsule_radius / self.r_t
        re = a.density * v * self.rs / a.viscosity
        lo, hi = mm.ca_range
        A = mm.radius_ratios
        fl = flowing

        def frac(mask):
            return float(np.sum(mask & fl) / max(1, fl.sum()))
        return {"throats": int(self.pn.Nt), "throats_with_flow": int(fl.sum()),
                "fraction_beta_outside": frac(self.beta_out), "beta_own_min": float(self.beta_own.min()),
                "beta_own_median": float(np.median(self.beta_own)), "beta_own_max": float(self.beta_own.max()),
                "fraction_abar_below": frac(abar < A[0]), "fraction_abar_above": frac(abar > A[-1]),
                "fraction_abar_at_most_1": frac(abar <= 1.0),
                "fraction_ca_below": frac(ca < lo), "fraction_ca_above": frac(ca > hi),
                "fraction_inside": frac((abar >= A[0]) & (abar <= A[-1]) & (ca >= lo) & (ca <= hi) & ~self.beta_out),
                "ca_s_median": float(np.median(ca[fl])) if np.isfinite(ca[fl]).all() else None,
                "re_median": float(np.median(re[fl])), "re_max": float(re[fl].max()),
                "map_re": 1.0}

    def advance(self, q_t, dpt, extra, gs_zero, t_step_end):
        """Move every capsule through its step's time budget at the step's (frozen) flows."""
        a, caps, pn = self.a, self.caps, self.pn
        conns = pn.conns
        # routing weights per incidence entry: outflow^n, normalised per pore
        out = self.inc_sign * q_t[self.inc_t]
        w = np.where(out > 0, out, 0.0)
        if a.routing == "faster":
            w = w ** a.routing_exponent
        tot = np.add.reduceat(w, self.inc_ptr[:-1]) if w.size else np.zeros(pn.Np)
        z = np.diff(self.inc_ptr)
        tot = np.where(z > 0, tot, 0.0)
        wn = w / np.repeat(np.where(tot > 0, tot, 1.0), z)
        cum = np.cumsum(wn)
        base = np.concatenate([[0.0], cum])[self.inc_ptr[:-1]]
        produced_step = 0
        for _ in range(100000):
            n = caps.n
            st = caps.state[:n]
            bud = caps.budget[:n]
            moving = np.flatnonzero((st == IN_THROAT) & (bud > 0))
            routing = np.flatnonzero((st == IN_PORE) & (bud > 0))
            if moving.size == 0 and routing.size == 0:
                break
            if moving.size:
                # progress in volume: the liquid volume that has passed the capsule's throat
                # since it entered, at the throat's current flow (frozen within the step)
                rate = np.abs(q_t[caps.throat[moving]])
                el0 = caps.elapsed[moving]
                el1 = np.minimum(el0 + caps.budget[moving] * rate, caps.stay[moving])
                tp = caps.tpass[moving]
                ts = (caps.stay[moving] - tp) / 2
                tpn = np.where(tp > 0, tp, 1.0)
                u0, u1 = (el0 - ts) / tpn, (el1 - ts) / tpn
                args_ = (caps.pa[moving], caps.pb[moving], caps.pc[moving], caps.pd[moving], caps.pk[moving])
                # the passage lasts tp/rate at this flow: its extra resistance integral in time
                dI = caps.ext[moving] / np.where(rate > 0, rate, 1.0) * (
                    profile_integral(u1, *args_) - profile_integral(u0, *args_))
                np.add.at(extra, caps.throat[moving], dI)
                fin = el1 >= caps.stay[moving]
                caps.budget[moving] = np.where(fin, caps.budget[moving] - (el1 - el0) / np.where(rate > 0, rate, 1.0), 0.0)
                caps.elapsed[moving] = el1
                done = moving[fin]
                caps.pore[done] = caps.down[done]
                caps.state[done] = IN_PORE
                caps.refused[done] = -1
                caps.budget[done] = np.maximum(caps.budget[done], 0.0)
                out_ = done[self.outlet[caps.pore[done]]]
                caps.state[out_] = PRODUCED
                caps.budget[out_] = 0.0
                produced_step += out_.size
            if routing.size:
                self.route(routing, q_t, dpt, tot, cum, base, wn, gs_zero)
        return produced_step

    def route(self, idx, q_t, dpt, tot, cum, base, wn, gs_zero):
        a, caps, pn = self.a, self.caps, self.pn
        conns = pn.conns
        p = caps.pore[idx]
        stuck = tot[p] <= 0
        caps.budget[idx[stuck]] = 0.0            # no outflow: the capsule waits in its pore
        idx, p = idx[~stuck], p[~stuck]
        if idx.size == 0:
            return
        u = self.rng.random(idx.size)
        target = base[p] + u * 1.0
        k = np.searchsorted(cum, target, side="right")
        k = np.clip(k, self.inc_ptr[p], self.inc_ptr[p + 1] - 1)
        bad = wn[k] <= 0
        for i in np.flatnonzero(bad):            # round-off at a segment's end: the widest branch
            s, e = self.inc_ptr[p[i]], self.inc_ptr[p[i] + 1]
            k[i] = s + int(np.argmax(wn[s:e]))
        th = self.inc_t[k]
        down = np.where(conns[th, 0] == p, conns[th, 1], conns[th, 0])
        q = np.abs(q_t[th])
        v = q / (math.pi * self.rs[th] ** 2)
        ca = a.viscosity * v / a.modulus if not gs_zero else np.full(v.shape, np.inf)
        abar = caps.radius[idx] / self.r_t[th]
        rule, m, f, outside = self.entry(abar, ca, self.beta_out[th], gs_zero)
        # one blocking capsule in a constriction at a time (the map's single capsule): a capsule
        # that would block (not a tracer, not smaller than the throat) whose throat holds one not
        # yet past the constriction (or held), or that another capsule takes in this same round,
        # waits in its pore and draws again at the next step
        blocks = (rule != "free") & (rule != "tracer")
        n = caps.n
        st = caps.state[:n]
        busy = np.zeros(pn.Nt, bool)
        ahead = caps.elapsed[:n] < (caps.stay[:n] + caps.tpass[:n]) / 2    # not yet past the constriction
        busy[caps.throat[:n][(((st == IN_THROAT) & ahead) | (st == HELD)) & (caps.blocks[:n] > 0)]] = True
        ok = ~blocks
        cand = np.flatnonzero(blocks & ~busy[th])
        if cand.size:
            _, fi = np.unique(th[cand], return_index=True)
            ok[cand[fi]] = True
        if not ok.all():
            wait = idx[~ok]
            caps.budget[wait] = 0.0
            self.queued += int(wait.size)
            self.queued_throats[th[~ok]] = True
            idx, p, th, down, q = idx[ok], p[ok], th[ok], down[ok], q[ok]
            rule, m, f, outside, blocks = rule[ok], m[ok], f[ok], outside[ok], blocks[ok]
            if idx.size == 0:
                return
        caps.blocks[idx] = blocks
        for r in np.unique(rule):
            sel = rule == r
            self.rule_capsules[r] += int(sel.sum())
            self.rule_throats[r][th[sel]] = True
        # a flag beside the rule: the throat's own beta is not the map's (the map's is used)
        bo = self.beta_out[th] & (rule != "tracer") & (rule != "free")
        if self.a.beta_outside == "nearest" and bo.any():
            self.rule_capsules["beta_nearest"] += int(bo.sum())
            self.rule_throats["beta_nearest"][th[bo]] = True
        go = (rule != "hold") & (rule != "refuse")
        # held: plugs the throat until its pressure reaches the entry pressure
        h = idx[rule == "hold"]
        if h.size:
            hs = rule == "hold"
            caps.state[h] = HELD
            caps.throat[h] = th[hs]
            caps.down[h] = down[hs]
            caps.q_ref[h] = q[hs]
            caps.p_entry[h] = q[hs] / self.flow.g0[th[hs]] + (1.0 / f[hs] - 1.0) * q[hs] * self.r_map[th[hs]]
            caps.budget[h] = 0.0
            self.set_passage(h, th[hs], q[hs], m[hs], f[hs])
        rf = idx[rule == "refuse"]
        if rf.size:
            caps.refused[rf] = th[rule == "refuse"]
            caps.budget[rf] = 0.0                # waits in the pore, tries again next step
        g = idx[go]
        if g.size:
            caps.state[g] = IN_THROAT
            caps.throat[g] = th[go]
            caps.down[g] = down[go]
            caps.elapsed[g] = 0.0
            caps.refused[g] = -1
            self.set_passage(g, th[go], q[go], m[go], f[go])

    def set_passage(self, i, th, q, m, f):
        """Capsules i entering throat th (at flow q; m, f from the map at that flow): the volume
        of liquid that carries them through the conduit (stay, its volume V_c, or the passage's if
        longer), the passage's volume T_hat pi Rs^3 (the passage time T_hat Rs/V at any flow),
        the extra-resistance integral per unit flow (m - 1) R_map V_pass, the profile."""
        caps = self.caps
        vpass = T_HAT * math.pi * self.rs[th] ** 3
        caps.tpass[i] = vpass
        caps.stay[i] = np.maximum(self.v_conduit[th], vpass)
        caps.ext[i] = np.maximum(m - 1.0, 0.0) * self.r_map[th] * vpass
        pa, pb, pc, pd, pk = profile_shape(m, f)
        caps.pa[i], caps.pb[i], caps.pc[i], caps.pd[i], caps.pk[i] = pa, pb, pc, pd, pk


# ---------------------------------------------------------------------------------------------
# results


def summarize(model):
    a, hist = model.a, model.hist
    inj_end = [r for r in hist if r["pv"] <= a.inject_pv * (1 + 1e-6)]
    last_inj = inj_end[-1] if inj_end else hist[0]
    last = hist[-1]
    s = {"pore_volume": model.pore_volume, "pv_time": model.pv_time, "dt": model.dt, "steps": len(hist),
         "solves": model.flow.solves, "solver": model.flow.solver_name, "stopped": model.stopped,
         "concentration": model.conc, "q0": model.q0, "dp0": model.dp0,
         "injected": last["injected"], "produced": last["produced"], "held": last["held"],
         "held_in_throats": last["held_in_throats"], "held_in_pores": last["held_in_pores"],
         "in_transit": last["in_transit"],
         "conserved": all(r["injected"] == r["produced"] + r["held"] + r["in_transit"] for r in hist),
         "k_over_k0_end_injection": last_inj["k_over_k0"], "resistance_factor": 1.0 / last_inj["k_over_k0"],
         "k_over_k0_end": last["k_over_k0"], "residual_resistance_factor": 1.0 / last["k_over_k0"],
         "k_over_k0_min": min(r["k_over_k0"] for r in hist),
         "fraction_held_end": last["held"] / max(1, last["injected"]),
         "fraction_produced_end": last["produced"] / max(1, last["injected"]),
         "rules_capsules": dict(model.rule_capsules),
         "rules_throats": {k: int(v.sum()) for k, v in model.rule_throats.items()},
         "queued_capsule_steps": model.queued, "queued_throats": int(model.queued_throats.sum()),
         "network_at_start": model.initial, "throats_clipped": model.clipped,
         "wall_s": model.wall_s, "solve_s": model.flow.solve_s}
    bt = [r["pv"] for r in hist if r["c_out_over_c_in"] >= 0.5]
    s["breakthrough_pv_half"] = bt[0] if bt else None
    if model.layered:
        s["flow_low_initial"] = model.initial_split
        s["flow_low_end_injection"] = last_inj["flow_low"]
        s["flow_low_end"] = last["flow_low"]
        s["diversion_end_injection"] = last_inj["flow_low"] - model.initial_split
        s["diversion_max"] = max(r["flow_low"] for r in hist) - model.initial_split
        s["held_low_end"], s["held_high_end"] = last["held_low"], last["held_high"]
        s["held_interface_end"] = last["held_interface"]
    return s


def simulate(args, mmap, pn, clipped, sign=0.0):
    model = Model(args, mmap, pn, clipped)
    model.sign = sign
    model.initial_split = None
    if model.layered:
        _, q_t, _ = model.flow.solve(model.flow.g0)
        model.initial_split = model.outlet_split(q_t)
    model.run()
    return model


def build(args):
    if args.network:
        return load_network(args.network, "xyz".index(args.axis))
    return layered_network(args.shape, args.spacing, args.throat_radius, args.low_throat_radius, args.throat_sigma,
                           args.low_fraction, args.pore_beta, args.seed), 0


def plain(s, args, band=None):
    n = s["network_at_start"]
    lines = []
    lines.append(f"network: {n['throats']} throats ({n['throats_with_flow']} with flow), pore volume {s['pore_volume']:.4g} m^3, "
                 f"{s['steps']} steps of {s['dt']:.4g} s ({s['dt'] / s['pv_time']:.4g} PV), solver {s['solver']}")
    lines.append(f"throats outside the map (median capsule, single-phase flow): beta {n['fraction_beta_outside']:.3f} "
                 f"(own beta {n['beta_own_min']:.3g}..{n['beta_own_max']:.3g}, map {R_beta(args)}), "
                 f"a/r_t above {n['fraction_abar_above']:.3f}, below {n['fraction_abar_below']:.3f} "
                 f"(<= 1: {n['fraction_abar_at_most_1']:.3f}), Ca_s below {n['fraction_ca_below']:.3f}, "
                 f"above {n['fraction_ca_above']:.3f}; inside {n['fraction_inside']:.3f}; "
                 f"Re median {n['re_median']:.3g} (max {n['re_max']:.3g}; the map's 1)")
    if s["throats_clipped"]:
        lines.append(f"throats narrowed to 0.99 x their smaller pore: {s['throats_clipped']}")
    lines.append(f"capsules: injected {s['injected']} = produced {s['produced']} + held {s['held']} "
                 f"(in throats {s['held_in_throats']}, refused in pores {s['held_in_pores']}) + in transit {s['in_transit']}"
                 f"  [{'conserved' if s['conserved'] else 'NOT CONSERVED'} at every step]")
    rc, rt = s["rules_capsules"], s["rules_throats"]
    tot = max(1, sum(rc[r] for r in RULES if r not in ("released", "beta_nearest")))
    lines.append("entries by rule (capsule entries / throats): " + ", ".join(
        f"{r} {rc[r]} ({rc[r] / tot:.3f}) / {rt[r]}" for r in RULES if rc[r] or r in ("map", "hold")))
    lines.append(f"waits for an occupied throat (capsule-steps / throats): {s['queued_capsule_steps']} / {s['queued_throats']}")
    bandtxt = ""
    if band:
        bandtxt = f" (map error band {band[0]['k_over_k0_end_injection']:.4f}..{band[1]['k_over_k0_end_injection']:.4f})"
    lines.append(f"K/K0 end of injection {s['k_over_k0_end_injection']:.5f}{bandtxt}, resistance factor "
                 f"{s['resistance_factor']:.4f}; after the flush K/K0 {s['k_over_k0_end']:.5f}, residual resistance "
                 f"factor {s['residual_resistance_factor']:.4f}")
    bt = s["breakthrough_pv_half"]
    lines.append(f"held fraction {s['fraction_held_end']:.4f}, produced {s['fraction_produced_end']:.4f}; "
                 f"effluent C/C0 = 0.5 at {('%.3f PV' % bt) if bt is not None else 'never'}")
    if "flow_low_initial" in s:
        lines.append(f"flow into the low-permeability layer: {s['flow_low_initial']:.4f} -> {s['flow_low_end_injection']:.4f} "
                     f"(end of injection, diversion {s['diversion_end_injection']:+.4f}) -> {s['flow_low_end']:.4f} "
                     f"(after the flush); held low/high/interface {s['held_low_end']}/{s['held_high_end']}/"
                     f"{s['held_interface_end']}")
    lines.append(f"cost: {s['wall_s']:.2f} s ({s['solve_s']:.2f} s in {s['solves']} pressure solves)")
    return "\n".join(lines)


def R_beta(args):
    return f"{args._map_beta:g}"


def plot_run(prefix, runs, labels, title):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    paths = []
    panels = [("breakthrough", "effluent C/C0", lambda r: r["c_out_over_c_in"]),
              ("resistance_factor", "resistance factor K0/K", lambda r: 1.0 / r["k_over_k0"]),
              ("flow_split", "fraction of the flow in the low-permeability layer", lambda r: r.get("flow_low", np.nan)),
              ("held", "held capsules", None)]
    for name, ylabel, fn in panels:
        fig, ax = plt.subplots(figsize=(6, 4))
        for (hist, band), lab, col in zip(runs, labels, ["C0", "C1", "C2", "C3", "C4"]):
            pv = np.array([r["pv"] for r in hist])
            if fn is not None:
                y = np.array([fn(r) for r in hist])
                if name == "breakthrough":
                    k = max(1, len(pv) // 50)
                    y = np.convolve(y, np.ones(k) / k, mode="same")
                ax.plot(pv, y, color=col, label=lab)
                if band is not None and name in ("resistance_factor", "flow_split"):
                    lo = np.array([fn(r) for r in band[0]])
                    hi = np.array([fn(r) for r in band[1]])
                    n = min(len(lo), len(hi), len(pv))
                    ax.fill_between(pv[:n], np.minimum(lo[:n], hi[:n]), np.maximum(lo[:n], hi[:n]), color=col, alpha=0.25)
            else:
                if "held_low" in hist[0]:
                    ax.plot(pv, [r["held_high"] for r in hist], color=col, label=f"{lab}: high layer")
                    ax.plot(pv, [r["held_low"] for r in hist], color=col, ls="--", label=f"{lab}: low layer")
                    ax.plot(pv, [r["held_interface"] for r in hist], color=col, ls=":", label=f"{lab}: interface")
                else:
                    ax.plot(pv, [r["held"] for r in hist], color=col, label=lab)
        ax.set_xlabel("injected pore volumes")
        ax.set_ylabel(ylabel)
        ax.set_title(title, fontsize=8)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = f"{prefix}{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


# ---------------------------------------------------------------------------------------------
# the command line


class Parser(argparse.ArgumentParser):
    def error(self, message):
        self.print_usage(sys.stderr)
        print(f"{PROG}: error: {message}", file=sys.stderr)
        sys.exit(2)


def add_run_options(ap):
    g = ap.add_argument_group("network")
    g.add_argument("--network", help="a network to import (openpnm.io): FILE.csv, FILE.mat or a Statoil PREFIX")
    g.add_argument("--axis", default="x", choices=["x", "y", "z"], help="flow axis of an imported network (x)")
    g.add_argument("--save-network", metavar="FILE", help="write the generated network (FILE.csv: openpnm.io CSV; FILE.mat: PoreSpy layout) and go on")
    g.add_argument("--shape", type=int, nargs=3, default=[12, 6, 6], metavar="N", help="pores per axis, flow along x (12 6 6)")
    g.add_argument("--spacing", type=float, default=100e-6, help="pore spacing [m] (100e-6)")
    g.add_argument("--throat-radius", type=float, default=12e-6, help="median throat radius, high layer [m] (12e-6)")
    g.add_argument("--low-throat-radius", type=float, default=None,
                   help="median throat radius of the low-permeability layer [m] (default: one layer)")
    g.add_argument("--low-fraction", type=float, default=0.5, help="height fraction of the low layer (0.5)")
    g.add_argument("--throat-sigma", type=float, default=0.25, help="log standard deviation of throat radii (0.25)")
    g.add_argument("--pore-beta", type=float, default=0.43, help="widest throat / pore radius of each pore (0.43)")
    g.add_argument("--seed", type=int, default=1, help="random seed: radii, injection, routing (1)")
    g = ap.add_argument_group("capsules")
    g.add_argument("--map", default=DEFAULT_MAP, help="the mobility map (data/mobility_map.csv)")
    g.add_argument("--law", default="hooke", help="membrane law (hooke, skalak: the map's)")
    g.add_argument("--capsule-radius", type=float, default=18e-6, help="median capsule radius a [m] (18e-6)")
    g.add_argument("--capsule-sigma", type=float, default=0.0, help="log standard deviation of the capsule radii (0)")
    g.add_argument("--preinflation", type=float, default=0.05, help="prestress alpha = a/a0 - 1 (0.05)")
    g.add_argument("--modulus", type=float, default=1e-4, help="surface shear modulus Gs [N/m]; 0: passive tracers (1e-4)")
    c = g.add_mutually_exclusive_group()
    c.add_argument("--concentration", type=float, default=None, help="capsules per m^3 of injected water")
    c.add_argument("--capsules", type=int, default=None, help="number of capsules over the injection (default 2000)")
    g = ap.add_argument_group("flow and rules")
    g.add_argument("--drive", default="rate", choices=["rate", "pressure"], help="constant rate or constant pressure (rate)")
    g.add_argument("--rate", type=float, default=None, help="injection rate [m^3/s] (default: Darcy velocity 1e-3 m/s over the inlet face)")
    g.add_argument("--pressure", type=float, default=None, help="pressure difference [Pa] (with --drive pressure; default: that of the rate)")
    g.add_argument("--viscosity", type=float, default=1e-3, help="water viscosity [Pa s] (1e-3)")
    g.add_argument("--density", type=float, default=1000.0, help="water density [kg/m^3], for the throats' Re (1000)")
    g.add_argument("--inject-pv", type=float, default=1.0, help="pore volumes of capsule suspension (1)")
    g.add_argument("--flush-pv", type=float, default=1.0, help="pore volumes of clean water after it (1)")
    g.add_argument("--dt-pv", type=float, default=0.01, help="time step in pore volumes (0.01)")
    g.add_argument("--dt", type=float, default=None, help="time step [s] (overrides --dt-pv)")
    g.add_argument("--routing", default="flow", choices=["flow", "faster"],
                   help="flow: outgoing throat with probability Q_t/sum Q; faster: Q_t^n/sum Q^n (flow)")
    g.add_argument("--routing-exponent", type=float, default=2.0, help="n of --routing faster (2)")
    g.add_argument("--outside", default="hold", choices=["hold", "refuse", "pass"],
                   help="a capsule the map says seals, above its a/r_t or below its Ca_s: hold (until the throat's "
                        "pressure reaches the entry pressure), refuse (it waits in the pore) or pass (clamped values) (hold)")
    g.add_argument("--beta-outside", default="nearest", choices=["nearest", "hold"],
                   help="a throat whose own beta is not the map's: the map's beta (nearest) or the --outside rule (nearest)")
    g.add_argument("--below-map", default="ramp", choices=["ramp", "free"], help="1 < a/r_t < the map's smallest (ramp)")
    g.add_argument("--held-conductance", type=float, default=1e-6, help="conductance left by a held capsule, x g0 (1e-6)")
    g.add_argument("--solver", default="auto", choices=["auto", "direct", "cg"],
                   help="pressure solver: direct (SuperLU) or cg (AMG-preconditioned CG) (auto: direct up to 3000 pores)")
    g.add_argument("--band", action="store_true", help="also run with f -/+ f_error: the map's error on K/K0")
    ap.add_argument("--json", action="store_true", help="print the summary and history as JSON")
    ap.add_argument("--plot", metavar="PREFIX", help="write PREFIXbreakthrough.png, ...resistance_factor, flow_split, held")


def check_run_args(args):
    def bad(k, v, allowed):
        raise UserError(f"--{k} {v}: allowed {allowed}")
    for k in ("spacing", "throat_radius", "capsule_radius", "viscosity", "density", "dt_pv", "pore_beta",
              "held_conductance"):
        v = getattr(args, k)
        if not (v > 0 and math.isfinite(v)):
            bad(k.replace("_", "-"), v, "> 0")
    if args.low_throat_radius is not None and not args.low_throat_radius > 0:
        bad("low-throat-radius", args.low_throat_radius, "> 0")
    if args.dt is not None and not args.dt > 0:
        bad("dt", args.dt, "> 0")
    for k in ("capsule_sigma", "throat_sigma", "modulus", "flush_pv"):
        v = getattr(args, k)
        if not (v >= 0 and math.isfinite(v)):
            bad(k.replace("_", "-"), v, ">= 0")
    if not args.inject_pv > 0:
        bad("inject-pv", args.inject_pv, "> 0")
    if not 0 < args.low_fraction < 1:
        bad("low-fraction", args.low_fraction, "in (0, 1)")
    if not args.pore_beta < 1:
        bad("pore-beta", args.pore_beta, "in (0, 1)")
    if min(args.shape) < 1 or args.shape[0] < 2:
        bad("shape", " ".join(map(str, args.shape)), "at least 2 pores along x and 1 across")
    if args.capsules is not None and args.capsules < 0:
        bad("capsules", args.capsules, ">= 0")
    if args.concentration is not None and not args.concentration >= 0:
        bad("concentration", args.concentration, ">= 0")
    if args.rate is not None and not args.rate > 0:
        bad("rate", args.rate, "> 0")
    if args.pressure is not None and not args.pressure > 0:
        bad("pressure", args.pressure, "> 0")
    if args.pressure is not None and args.drive != "pressure":
        bad("pressure", args.pressure, "only with --drive pressure")
    if not args.routing_exponent >= 1:
        bad("routing-exponent", args.routing_exponent, ">= 1")
    if args.law not in LAWS:
        bad("law", args.law, ", ".join(LAWS))
    if args.concentration is None and args.capsules is None:
        args.capsules = 2000


def prepare(args):
    check_run_args(args)
    mmap = MobilityMap(args.map, args.law)
    mmap.check_alpha(args.preinflation)
    args._map_beta = mmap.beta
    pn, clipped = build(args)
    if args.save_network:
        save_network(pn, args.save_network)
    if args.rate is None or args.drive == "pressure":
        # the rate of a Darcy velocity of 1 mm/s over the inlet face (bounding box)
        ax = getattr(pn, "settings_axis", 0)
        # the bounding box of the pore centres widened by the median throat length (a lattice's
        # n x spacing)
        d = np.linalg.norm(pn.coords[pn.conns[:, 0]] - pn.coords[pn.conns[:, 1]], axis=1)
        ext = pn.coords.max(axis=0) - pn.coords.min(axis=0) + float(np.median(d))
        area = float(np.prod([ext[i] for i in range(3) if i != ax]))
        if args.rate is None:
            args.rate = 1e-3 * area
    if args.drive == "pressure" and args.pressure is None:
        f = Flow(pn, args.viscosity, "direct" if pn.Np <= 3000 else "cg")
        _, _, q = f.solve(f.g0)
        args.pressure = args.rate / q
    return mmap, pn, clipped


def cmd_run(args):
    mmap, pn, clipped = prepare(args)
    model = simulate(args, mmap, pn, clipped)
    s = summarize(model)
    band = None
    band_models = None
    if args.band:
        band_models = [simulate(args, mmap, pn, clipped, sign) for sign in (+1.0, -1.0)]
        band = [summarize(m) for m in band_models]
        s["k_over_k0_end_injection_band"] = sorted([band[0]["k_over_k0_end_injection"], band[1]["k_over_k0_end_injection"]])
        s["k_over_k0_end_band"] = sorted([band[0]["k_over_k0_end"], band[1]["k_over_k0_end"]])
    if args.plot:
        bh = (band_models[0].hist, band_models[1].hist) if band_models else None
        plot_run(args.plot, [(model.hist, bh)], [f"Gs = {args.modulus:g} N/m"],
                 f"{args.law}, a = {args.capsule_radius:g} m, alpha = {args.preinflation:g}")
    if args.json:
        print(json.dumps({"summary": s, "history": model.hist, "map": {"path": args.map, "law": args.law,
                          "beta": mmap.beta, "radius_ratio": mmap.radius_ratios.tolist(),
                          "preinflation": mmap.preinflations.tolist(), "ca_s": list(mmap.ca_range),
                          "r_hat": R_HAT, "t_hat": T_HAT},
                          "throats": throat_table(model) if pn.Nt <= 10 else None}, allow_nan=False))
    else:
        print(plain(s, args, sorted(band, key=lambda b: b["k_over_k0_end_injection"]) if band else None))
    return 0


def throat_table(model):
    return [{"r_t": float(model.r_t[i]), "beta_own": float(model.beta_own[i]), "g0": float(model.flow.g0[i]),
             "r_map": float(model.r_map[i]), "rs": float(model.rs[i]), "v_conduit": float(model.v_conduit[i])}
            for i in range(model.pn.Nt)]


STUDY_MODULI = (1e-5, 1e-4, 1e-3)


def cmd_study(args):
    """Layered network, three stiffnesses: flow diverted into the low-permeability layer."""
    out = args.out
    os.makedirs(out, exist_ok=True)
    ap = Parser(prog=PROG)
    add_run_options(ap)
    base = ["--shape", *map(str, args.shape), "--low-throat-radius", str(args.low_throat_radius),
            "--throat-radius", str(args.throat_radius), "--capsules", str(args.capsules),
            "--inject-pv", str(args.inject_pv), "--flush-pv", str(args.flush_pv), "--seed", str(args.seed),
            "--capsule-sigma", str(args.capsule_sigma), "--law", args.law, "--map", args.map]
    runs, labels, rows = [], [], []
    for gs in STUDY_MODULI:
        a = ap.parse_args(base + ["--modulus", str(gs)])
        mmap, pn, clipped = prepare(a)
        model = simulate(a, mmap, pn, clipped)
        s = summarize(model)
        bm = [simulate(a, mmap, pn, clipped, sign) for sign in (+1.0, -1.0)]
        bs = [summarize(m) for m in bm]
        s["band_k_over_k0_end_injection"] = sorted(b["k_over_k0_end_injection"] for b in bs)
        s["band_diversion_end_injection"] = sorted(b["diversion_end_injection"] for b in bs)
        s["modulus"] = gs
        rows.append(s)
        runs.append((model.hist, (bm[0].hist, bm[1].hist)))
        labels.append(f"Gs = {gs:g} N/m")
        print(f"Gs = {gs:g} N/m", file=sys.stderr)
        print(plain(s, a), file=sys.stderr)
    paths = plot_run(os.path.join(out, ""), runs, labels,
                     f"layered {'x'.join(map(str, args.shape))}, r_t {args.throat_radius:g}/{args.low_throat_radius:g} m, "
                     f"{args.law}, a = 18e-6 m, {args.capsules} capsules")
    print("| Gs [N/m] | median Ca_s (start) | K/K0 end of injection (band) | RRF | held | low-layer flow: start → end of injection (diversion, band) | after flush | held high/low/interface |")
    print("|---|---|---|---|---|---|---|---|")
    for s in rows:
        b, d = s["band_k_over_k0_end_injection"], s["band_diversion_end_injection"]
        print(f"| {s['modulus']:g} | {s['network_at_start']['ca_s_median']:.3g} | {s['k_over_k0_end_injection']:.4f} "
              f"({b[0]:.4f}–{b[1]:.4f}) | {s['residual_resistance_factor']:.4f} | {s['fraction_held_end']:.3f} | "
              f"{s['flow_low_initial']:.4f} → {s['flow_low_end_injection']:.4f} ({s['diversion_end_injection']:+.4f}, "
              f"{d[0]:+.4f}…{d[1]:+.4f}) | {s['flow_low_end']:.4f} | {s['held_high_end']}/{s['held_low_end']}/"
              f"{s['held_interface_end']} |")
    for p in paths:
        print(f"wrote {p}", file=sys.stderr)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump({"rows": rows}, fh, indent=1, allow_nan=False)
    return 0


def cmd_query(args):
    """ā α β Ca_s per line on stdin -> one JSON object per line: the map's f, f_error,
    dp_mean_passage_ratio at the point (inside the map only, as `capflow mobility`)."""
    mmap = MobilityMap(args.map, args.law)
    for n, line in enumerate(sys.stdin):
        if not line.strip():
            continue
        try:
            abar, alpha, beta, ca = (float(x) for x in line.split())
        except ValueError:
            raise UserError(f"stdin line {n + 1}: {line.strip()!r}; allowed: four numbers (a_bar alpha beta Ca_s)")
        A = mmap.radius_ratios
        lo, hi = mmap.ca_range
        if not (A[0] <= abar <= A[-1]):
            raise UserError(f"radius_ratio {abar}: allowed [{A[0]}, {A[-1]}]")
        if not (lo <= ca <= hi):
            raise UserError(f"ca_s {ca}: allowed [{lo}, {hi}]")
        if abs(beta - mmap.beta) > 1e-9:
            raise UserError(f"beta {beta}: allowed {mmap.beta}")
        m, f, e, sealed = mmap.raw(np.array([abar]), alpha, np.array([ca]))
        print(json.dumps({"f": float(f[0]), "f_error": float(e[0]), "dp_mean_passage_ratio": float(m[0]),
                          "sealed": bool(sealed[0])}))
    return 0


def main(argv=None):
    ap = Parser(prog=PROG, description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", parser_class=Parser)
    r = sub.add_parser("run", help="one population through one network")
    add_run_options(r)
    s = sub.add_parser("study", help="the layered study: three stiffnesses, plots")
    s.add_argument("--out", default=os.path.join(ROOT, "docs", "img", "porous_media"), help="folder of the PNGs")
    s.add_argument("--json", metavar="FILE", help="write the rows as JSON")
    s.add_argument("--shape", type=int, nargs=3, default=[16, 8, 8])
    s.add_argument("--throat-radius", type=float, default=12e-6)
    s.add_argument("--low-throat-radius", type=float, default=7e-6)
    s.add_argument("--capsules", type=int, default=800)
    s.add_argument("--capsule-sigma", type=float, default=0.1)
    s.add_argument("--inject-pv", type=float, default=2.0)
    s.add_argument("--flush-pv", type=float, default=1.0)
    s.add_argument("--seed", type=int, default=1)
    s.add_argument("--law", default="hooke")
    s.add_argument("--map", default=DEFAULT_MAP)
    q = sub.add_parser("query", help="the map at points read from stdin (a_bar alpha beta Ca_s per line)")
    q.add_argument("--map", default=DEFAULT_MAP)
    q.add_argument("--law", default="hooke")
    argv = list(sys.argv[1:] if argv is None else argv)
    # a negative number in scientific notation ("-1e-6") is a value, not an option, for argparse
    # too: "--key -1e-6" -> "--key=-1e-6", so that the range check names it
    merged = []
    for tok in argv:
        if re.match(r"^-[0-9.]", tok) and merged and merged[-1].startswith("--") and "=" not in merged[-1]:
            merged[-1] = f"{merged[-1]}={tok}"
        else:
            merged.append(tok)
    args = ap.parse_args(merged)
    if args.command is None:
        ap.error("a command is required; allowed: run, study, query")
    try:
        return {"run": cmd_run, "study": cmd_study, "query": cmd_query}[args.command](args)
    except UserError as e:
        print(f"{PROG}: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
