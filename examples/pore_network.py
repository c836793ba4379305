#!/usr/bin/env python3
"""The mobility factor in a pore network: how much capsules passing the
throats of a pore network reduce its permeability, from capflow's mobility map. A static bound
(the quickest example); the model in time (injection, routing, trapping, flow diversion) is
scripts/capsule_network.py (docs/porous_media.md).

    examples/pore_network.py [--map data/mobility_map.csv] [--shape 10 10 10]
                             [--modulus 1e-5 3e-5 1e-4 3e-4 1e-3] [--plot k.png] [--json]

Network. A cubic lattice of nx x ny x nz pores at spacing Lc (OpenPNM `network.Cubic`).
Throat radii r_t are lognormal (median r_med, log standard deviation sigma), drawn from
numpy's `default_rng(seed)` and clipped to [r_med e^-3sigma, min(r_med e^3sigma, 0.45 beta Lc)].
A pore is a sphere of radius r_p = max(r_t of its throats) / beta, so the clip keeps
r_p <= 0.45 Lc and neighbouring spheres never overlap. A pore's widest throat thus has the
map's throat/pore radius ratio beta exactly, its others a smaller one; every throat is taken as
the map's constricted capillary with that beta and wide radius Rs = r_t / beta.

Flow. Stokes flow (OpenPNM `StokesFlow`, direct solve by `ScipySpsolve`) with conduit
(half pore, throat, half pore) conductances g0 of Hagen-Poiseuille flow in spheres and
cylinders (`hydraulic_size_factors.spheres_and_cylinders`, `hydraulic_conductance.
hagen_poiseuille`), viscosity mu; the pressure is fixed on the pores of the faces x = min and
x = max, the other faces are closed. The flow is scaled to the injection (Darcy) velocity U:
Q = U A, A = ny nz Lc^2. A throat's flow is Q_t = g |p_i - p_j|. The permeability is
K = Q mu L / (A dP), L = (nx - 1) Lc (between the centres of the two face layers). Inertia is
neglected in the network; the map's values are taken at the Re of its sweeps.

Capsules. One population: radius a, preinflation alpha, membrane law, surface shear modulus
Gs. Dilute: capsules do not interact, a conduit holds at most one, and the flow sees a capsule
only through its conduit's resistance. In throat t: a_bar = a / r_t and Ca_s = mu V_t / Gs,
V_t = Q_t / (pi Rs^2) the mean speed in the wide section (the map's V, the mean inlet speed
of the constricted capillary).

Map. m = mean dP/dPc over a passage (`dp_mean_passage_ratio`) and f = dPc/dPmax, from the
map's rows of the scene, law and beta: at each (a_bar, alpha) node (a "corner") monotone PCHIP
in ln Ca_s (scipy `PchipInterpolator`) over the corner's run of consecutive ok nodes that
holds the two nodes bracketing Ca_s, then linear in a_bar and in alpha: the rule of
`capflow mobility`, and its numbers wherever it answers. Failed nodes, and ok nodes without
dp_mean_passage_ratio, are dropped: between the two ok nodes around them (where `capflow
mobility` refuses) the PCHIP of the corner's column without them. Outside what the map answers:
  - Ca_s next to a sealed node of a corner (bracketed by it, or below a sealed lowest node):
    that corner says sealed, with the values of its nearest ok node; the throat is sealed
    when the corners saying so carry at least half of the interpolation weight.
  - Ca_s below a corner's lowest node (ok): that node's values (clipped: a lower bound on the
    blocking by stiffer capsules).
  - Ca_s above a corner's highest ok node N: the excesses m - 1 and 1/f - 1 decay as
    (Ca_s / Ca_N)^-p from N, p fitted on the two highest ok nodes but at least 1 (for
    Ca_s -> oo the membrane tension is Gs times a strain the geometry bounds, so the extra
    pressure relative to the viscous one falls at least as 1/Ca_s); m, f -> 1.
  - a_bar below the smallest mapped a_min: `--below-map ramp` (default): the excesses of a_min
    at the same Ca_s times (a_bar - 1)/(a_min - 1), none for a_bar <= 1 (a capsule no larger
    than the throat passes freely), never sealed; `free`: no blocking (m = f = 1).
  - a_bar above the largest mapped a_max: the values of a_max (clipped: a lower bound on the
    blocking by larger capsules).
  - alpha or beta outside the map's range, or off the node of a one-node axis: refused.

Conductance. A conduit that holds a capsule for the fraction phi_t of the time has the mean
resistance (1 - phi_t)/g0 + phi_t m_t/g0 at the same flow, so g_t = g0 / (1 + phi_t (m_t - 1)).
A sealed conduit that receives capsules (phi_t > 0) keeps 1e-9 g0 (the capsule stays; the
factor keeps the system regular). The occupancy: `--occupancy PHI` (default 1: every throat
that carries flow always holds a capsule, the upper bound), or `--concentration C` (capsules
per m^3 of liquid): capsules arrive at the rate C Q_t and stay tau_t = V_t / Q_t (they move
with the mean liquid speed through the conduit volume V_t = pi r_t^2 l_t + V_p1/z_1 + V_p2/z_2,
each pore's sphere shared equally among its z throats), so phi_t = min(1, C Q_t tau_t) =
min(1, C V_t). A throat without flow holds no capsule.

K/K0. With the g_t the pressure is solved again at the same dP: K/K0 = Q/Q0. `--passes N`
(default 1) repeats N - 1 times: the throat flows of the reduced network at the same U give new
Ca_s, m_t and g_t (from g0), a fixed-point iteration toward a self-consistent state. A throat
blocks when it holds a capsule (phi_t > 0) and is sealed or has m_t > 1 + `--blocking-threshold`.
Throat statistics (median Ca_s, fractions) are over the throats that carry flow (those inside a
face at fixed pressure carry none).

Limits that follow: Gs -> 0 (Ca_s -> oo) gives K/K0 -> 1; phi = 0 gives K/K0 = 1 exactly;
K/K0 falls as Gs rises wherever m falls with Ca_s. The planar `constricted_channel` map can
be chosen (`--scene channel`) but its use for a 3D throat is an analogy; the default is the
axisymmetric `constricted_capillary`.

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
import math  # noqa: E402

import numpy as np  # noqa: E402
import openpnm as op  # noqa: E402
from scipy.interpolate import PchipInterpolator  # noqa: E402

DEFAULT_MAP = os.path.join(ROOT, "data", "mobility_map.csv")
SCENES = {"channel": "constricted_channel", "capillary": "constricted_capillary",
          "constricted_channel": "constricted_channel", "constricted_capillary": "constricted_capillary"}
SEALED_FACTOR = 1e-9   # conductance left to a sealed conduit, relative to g0
RADIUS_CLIP = 0.45     # largest pore radius, relative to the spacing


class MapError(Exception):
    """The map cannot answer what the network needs (bad input)."""


# ---------------------------------------------------------------------------------------------
# the mobility map


def number(text):
    """A CSV cell as a float, or None when empty or not a number."""
    try:
        x = float(text)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def read_map(path):
    """The map's rows as dicts (columns by name; surrounding blanks stripped)."""
    with open(path, newline="") as fh:
        rows = [{k.strip(): (v or "").strip() for k, v in r.items() if k} for r in csv.DictReader(fh)]
    need = ["scene", "law", "radius_ratio", "preinflation", "beta", "ca_s", "status", "f", "dp_mean_passage_ratio"]
    if not rows:
        raise MapError(f"{path}: no rows")
    missing = [c for c in need if c not in rows[0]]
    if missing:
        raise MapError(f"{path}: missing column(s) {', '.join(missing)}")
    return rows


def key(x):
    """A node coordinate as a dictionary key (12 significant digits)."""
    return float(f"{x:.12g}")


def pchip_runs(ca, m, f, breaks):
    """The runs of consecutive nodes not in `breaks`: (run index per node, -1 for none;
    [(PCHIP of m, PCHIP of f) in ln Ca_s per run of two or more nodes])."""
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
            interps.append((PchipInterpolator(x, m[i:j + 1]), PchipInterpolator(x, f[i:j + 1])))
            run_of[i:j + 1] = len(interps) - 1
        i = j + 1
    return run_of, interps


class Corner:
    """One (a_bar, alpha) node's column in Ca_s, evaluated as the module docstring says.

    `nodes` are (Ca_s, status, m, f), status "ok" (with m and f), "sealed" or "failed". The
    failed nodes are dropped from the column (self.ca, self.sealed, ...). Between two ok nodes
    that are neighbours in the full column, the PCHIP of their run of consecutive ok nodes in
    the full column (capflow mobility's rule); across failed nodes, the PCHIP of their run in
    the column without the failed nodes."""

    def __init__(self, nodes, where):
        full = sorted(nodes, key=lambda n: n[0])
        ca_full = np.array([n[0] for n in full])
        if np.unique(ca_full).size != ca_full.size:
            raise MapError(f"{where}: two nodes at the same Ca_s")
        status = [n[1] for n in full]
        m_full = np.array([n[2] if n[1] == "ok" else np.nan for n in full])
        f_full = np.array([n[3] if n[1] == "ok" else np.nan for n in full])
        self.index = np.array([k for k, st in enumerate(status) if st != "failed"], dtype=int)
        if self.index.size == 0:
            raise MapError(f"{where}: no ok node with f and dp_mean_passage_ratio")
        self.ca, self.m, self.f = ca_full[self.index], m_full[self.index], f_full[self.index]
        self.sealed = np.array([status[k] == "sealed" for k in self.index], dtype=bool)
        self.ok = np.flatnonzero(~self.sealed)
        if self.ok.size == 0:
            raise MapError(f"{where}: no ok node with f and dp_mean_passage_ratio")
        strict_full, self.strict = pchip_runs(ca_full, m_full, f_full, np.array([st != "ok" for st in status]))
        self.strict_of = strict_full[self.index]
        self.loose_of, self.loose = pchip_runs(self.ca, self.m, self.f, self.sealed)
        # the tail beyond the highest ok node
        n = self.ok[-1]
        prev = self.ok[-2] if self.ok.size > 1 else None
        self.tail = (self.ca[n], self.m[n] - 1.0, tail_exponent(self.ca, self.m - 1.0, prev, n),
                     1.0 / self.f[n] - 1.0, tail_exponent(self.ca, 1.0 / self.f - 1.0, prev, n))

    def nearest_ok(self, ca):
        """The index of the ok node nearest to each Ca_s in ln Ca_s."""
        d = np.abs(np.log(ca)[:, None] - np.log(self.ca[self.ok])[None, :])
        return self.ok[np.argmin(d, axis=1)]

    def __call__(self, ca):
        """(m, f, sealed) at the Ca_s values `ca` (> 0)."""
        ca = np.asarray(ca, dtype=float)
        m = np.empty_like(ca)
        f = np.empty_like(ca)
        sealed = np.zeros(ca.shape, dtype=bool)
        n_last = self.ca.size - 1
        below = ca < self.ca[0]
        above = ca > self.ca[-1]
        within = ~below & ~above
        i = np.clip(np.searchsorted(self.ca, ca, side="right") - 1, 0, n_last)
        on_node = within & (ca == self.ca[i])
        j = np.minimum(i + 1, n_last)
        between = within & ~on_node
        # below the column: the lowest node's state; on a node: the node's; between two nodes:
        # sealed if either is, else PCHIP on their run
        sealed[below] = self.sealed[0]
        sealed[on_node] = self.sealed[i[on_node]]
        sealed[between] = self.sealed[i[between]] | self.sealed[j[between]]
        # sealed answers and the clip below take the nearest ok node's values
        near = sealed | below
        if near.any():
            k = self.nearest_ok(ca[near])
            m[near], f[near] = self.m[k], self.f[k]
        node_ok = on_node & ~sealed
        m[node_ok], f[node_ok] = self.m[i[node_ok]], self.f[i[node_ok]]
        interp = between & ~sealed
        neighbours = self.index[j] == self.index[i] + 1
        for runs, run_of, use in ((self.strict, self.strict_of, neighbours), (self.loose, self.loose_of, ~neighbours)):
            for r, (pm, pf) in enumerate(runs):
                sel = interp & use & (run_of[i] == r)
                x = np.log(ca[sel])
                m[sel], f[sel] = pm(x), pf(x)
        if above.any():
            ca_n, em, pm_, ef, pf_ = self.tail
            s = ca[above] / ca_n
            m[above] = 1.0 + em * s ** -pm_
            f[above] = 1.0 / (1.0 + ef * s ** -pf_)
        return m, f, sealed


def tail_exponent(ca, excess, prev, n):
    """p of the power-law tail excess ~ Ca_s^-p: from the two highest ok nodes where both
    excesses are positive, at least 1; 1 otherwise."""
    if prev is None or not (excess[prev] > 0 and excess[n] > 0):
        return 1.0
    return max(1.0, math.log(excess[prev] / excess[n]) / math.log(ca[n] / ca[prev]))


class MobilityMap:
    """The map of one scene, law and beta: corners over (a_bar, alpha)."""

    def __init__(self, rows, scene, law, beta, source):
        self.source, self.scene, self.law = source, scene, law
        mine = [r for r in rows if r["scene"] == scene and r["law"] == law]
        if not mine:
            have = sorted({(r["scene"], r["law"]) for r in rows})
            raise MapError(f"{source}: no rows of {scene}/{law}; the map has {have}")
        betas = sorted({key(float(r["beta"])) for r in mine})
        if beta is None:
            if len(betas) != 1:
                raise MapError(f"{source}: {scene}/{law} has beta {betas}: pass --beta")
            beta = betas[0]
        if key(beta) not in betas:
            raise MapError(f"--beta {beta}: {scene}/{law} has beta {betas} only (no interpolation in beta)")
        self.beta = key(beta)
        mine = [r for r in mine if key(float(r["beta"])) == self.beta]
        self.counts = {s: sum(r["status"] == s for r in mine) for s in ("ok", "sealed", "failed")}
        nodes = {}
        for r in mine:
            c = (key(float(r["radius_ratio"])), key(float(r["preinflation"])))
            ca, status = float(r["ca_s"]), r["status"]
            m, f = number(r["dp_mean_passage_ratio"]), number(r["f"])
            if status not in ("ok", "sealed", "failed", "pending", "excluded"):
                raise MapError(f"{source}: unknown status {status!r}")
            if status in ("pending", "excluded"):
                status = "failed"          # not run: f unknown, as for a failed node
            if status == "ok" and (m is None or f is None):
                status = "failed"          # an ok node without m or f counts as failed
            nodes.setdefault(c, []).append((ca, status, m, f))
        self.radius_ratios = np.array(sorted({c[0] for c in nodes}))
        self.preinflations = np.array(sorted({c[1] for c in nodes}))
        self.nodes = nodes
        self.corners = {}
        ok_ca = [n[0] for ns in nodes.values() for n in ns if n[1] == "ok"]
        if not ok_ca:
            raise MapError(f"{source}: {scene}/{law} has no ok node with f and dp_mean_passage_ratio")
        self.ca_range = (min(ok_ca), max(ok_ca))

    def corner(self, a, alpha):
        """The Corner at node (a, alpha), built on first use."""
        c = (a, alpha)
        if c not in self.corners:
            where = f"{self.source}: {self.scene}/{self.law} at radius_ratio {a}, preinflation {alpha}, beta {self.beta}"
            if c not in self.nodes:
                raise MapError(f"{where}: missing from the grid")
            self.corners[c] = Corner(self.nodes[c], where)
        return self.corners[c]

    def alpha_weights(self, alpha):
        """{alpha node: weight} of the linear interpolation in alpha (refused outside)."""
        p = self.preinflations
        if p.size == 1:
            if abs(alpha - p[0]) <= 1e-9 * max(1.0, abs(p[0])):
                return {p[0]: 1.0}
            raise MapError(f"--preinflation {alpha}: the map has preinflation {p[0]} only")
        if not p[0] <= alpha <= p[-1]:
            raise MapError(f"--preinflation {alpha}: outside the map's preinflation {list(p)}")
        w = {q: float(np.interp(alpha, p, (p == q).astype(float))) for q in p}
        return {q: v for q, v in w.items() if v > 0}

    def __call__(self, abar, alpha, ca, below="ramp"):
        """(m, f, sealed) per throat at radius ratios `abar`, preinflation `alpha` and Ca_s
        `ca` (> 0), with the rules of the module docstring."""
        abar = np.asarray(abar, dtype=float)
        A = self.radius_ratios
        x = np.clip(abar, A[0], A[-1])
        m_excess = np.zeros_like(abar)
        f_blend = np.zeros_like(abar)
        vote = np.zeros_like(abar)
        for q, wq in self.alpha_weights(alpha).items():
            for a in A:
                w = wq * np.interp(x, A, (A == a).astype(float))
                sel = w > 0
                if not sel.any():
                    continue
                mc, fc, sc = self.corner(a, q)(ca[sel])
                m_excess[sel] += w[sel] * (mc - 1.0)
                f_blend[sel] += w[sel] * fc
                vote[sel] += w[sel] * sc
        sealed = vote >= 0.5
        small = abar < A[0]
        if below == "free" or A[0] <= 1.0:
            scale = np.where(small, 0.0, 1.0)
        else:
            scale = np.where(small, np.clip((abar - 1.0) / (A[0] - 1.0), 0.0, 1.0), 1.0)
        sealed &= ~small
        return 1.0 + scale * m_excess, 1.0 / (1.0 + scale * (1.0 / f_blend - 1.0)), sealed


# ---------------------------------------------------------------------------------------------
# the network


def throat_radii(rng, n, median, sigma, r_max):
    """n lognormal throat radii, clipped to [median e^-3sigma, min(median e^3sigma, r_max)]."""
    r = rng.lognormal(mean=math.log(median), sigma=sigma, size=n)
    return np.clip(r, median * math.exp(-3 * sigma), min(median * math.exp(3 * sigma), r_max))


def pore_radii(conns, n_pores, r_t, beta):
    """Each pore's radius: its widest throat's radius over beta."""
    r = np.zeros(n_pores)
    np.maximum.at(r, conns[:, 0], r_t)
    np.maximum.at(r, conns[:, 1], r_t)
    return r / beta


def build_network(shape, spacing, r_median, sigma, beta, seed):
    """The cubic network with throat and pore diameters and hydraulic size factors."""
    pn = op.network.Cubic(shape=list(shape), spacing=spacing)
    r_t = throat_radii(np.random.default_rng(seed), pn.Nt, r_median, sigma, RADIUS_CLIP * beta * spacing)
    pn["throat.diameter"] = 2 * r_t
    pn["pore.diameter"] = 2 * pore_radii(pn.conns, pn.Np, r_t, beta)
    pn.add_model(propname="throat.conduit_lengths", model=op.models.geometry.conduit_lengths.spheres_and_cylinders)
    pn.add_model(propname="throat.hydraulic_size_factors",
                 model=op.models.geometry.hydraulic_size_factors.spheres_and_cylinders)
    pn.regenerate_models()
    return pn


def liquid(pn, mu):
    """The liquid phase with viscosity mu and Hagen-Poiseuille conductances g0."""
    phase = op.phase.Phase(network=pn)
    phase["pore.viscosity"] = mu
    phase["throat.viscosity"] = mu
    phase.add_model(propname="throat.hydraulic_conductance", model=op.models.physics.hydraulic_conductance.hagen_poiseuille)
    phase.regenerate_models()
    return phase


def conduit_volumes(pn):
    """V_t = pi r_t^2 l_t + V_p1/z_1 + V_p2/z_2 (pore spheres shared equally among their throats)."""
    r_t = pn["throat.diameter"] / 2
    r_p = pn["pore.diameter"] / 2
    z = np.bincount(pn.conns.ravel(), minlength=pn.Np)
    share = 4.0 / 3.0 * math.pi * r_p ** 3 / np.maximum(z, 1)
    return math.pi * r_t ** 2 * pn["throat.conduit_lengths"][:, 1] + share[pn.conns].sum(axis=1)


def solve(pn, phase, g, dp):
    """Pressures and the total flow rate Q for conductances g and dP across x."""
    phase["throat.hydraulic_conductance"] = g
    sf = op.algorithms.StokesFlow(network=pn, phase=phase)
    sf.set_value_BC(pores=pn.pores("xmin"), values=dp)
    sf.set_value_BC(pores=pn.pores("xmax"), values=0.0)
    sf.run(solver=op.solvers.ScipySpsolve())
    p = np.array(sf["pore.pressure"])
    q = float(sf.rate(pores=pn.pores("xmin"))[0])
    pn.project.remove(sf)  # the project is a list of its objects
    return p, abs(q)


def throat_flows(conns, g, p):
    """Q_t = g |p_i - p_j|."""
    return g * np.abs(p[conns[:, 0]] - p[conns[:, 1]])


def local_parameters(q_t, r_t, a, beta, mu, gs):
    """(a_bar, Ca_s) per throat: a / r_t and mu V_t / Gs, V_t = Q_t / (pi (r_t/beta)^2)."""
    v = q_t / (math.pi * (r_t / beta) ** 2)
    return a / r_t, mu * v / gs


def occupancy(q_t, volumes, phi=None, concentration=None):
    """phi_t: phi (or min(1, C V_t)) where the throat carries flow, else 0."""
    occ = np.full(q_t.shape, phi) if concentration is None else np.minimum(1.0, concentration * volumes)
    return np.where(q_t > 0, occ, 0.0)


def reduced_conductance(g0, phi, m, sealed):
    """g0 / (1 + phi (m - 1)); SEALED_FACTOR g0 where a sealed throat receives capsules."""
    return np.where(sealed & (phi > 0), SEALED_FACTOR * g0, g0 / (1.0 + phi * (m - 1.0)))


def permeability(q, mu, length, area, dp):
    """Darcy: K = Q mu L / (A dP)."""
    return q * mu * length / (area * dp)


# ---------------------------------------------------------------------------------------------
# the study


def study(args, mmap):
    """The network, its single-phase state, and one result per modulus."""
    pn = build_network(args.shape, args.spacing, args.throat_radius, args.throat_sigma, mmap.beta, args.seed)
    phase = liquid(pn, args.viscosity)
    g0 = np.array(phase["throat.hydraulic_conductance"])
    r_t = pn["throat.diameter"] / 2
    nx, ny, nz = args.shape
    length, area = (nx - 1) * args.spacing, ny * nz * args.spacing ** 2
    # every solve is at dP = 1 Pa: the flow is linear in dP, scaled by dp to the velocity U
    p1, q1 = solve(pn, phase, g0, 1.0)
    dp = args.velocity * area / q1
    k0 = permeability(q1, args.viscosity, length, area, 1.0)
    q_single = throat_flows(pn.conns, g0, p1) * dp
    volumes = conduit_volumes(pn)
    results = []
    for gs in args.modulus:
        r = one_modulus(gs, args, mmap, pn, phase, g0, r_t, q_single, volumes, dp)
        r["k"] = permeability(r.pop("q_unit"), args.viscosity, length, area, 1.0)
        r["k_over_k0"] = r["k"] / k0
        results.append(r)
    flowing = q_single > 0
    mu_v = local_parameters(q_single[flowing], r_t[flowing], 0.0, mmap.beta, args.viscosity, 1.0)[1]
    network = {"shape": list(args.shape), "spacing": args.spacing, "pores": int(pn.Np), "throats": int(pn.Nt),
               "throat_radius_median": float(np.median(r_t)), "throat_radius_min": float(r_t.min()),
               "throat_radius_max": float(r_t.max()), "pore_radius_max": float(pn["pore.diameter"].max() / 2),
               "dp": dp, "k0": k0, "mu_v_min": float(mu_v.min()), "mu_v_median": float(np.median(mu_v))}
    return network, results


def one_modulus(gs, args, mmap, pn, phase, g0, r_t, q_single, volumes, dp):
    """The throat statistics and the total flow at dP = 1 Pa (q_unit) for surface modulus gs."""
    q_t = q_single
    for _ in range(args.passes):
        q_used = q_t
        abar, ca = local_parameters(q_used, r_t, args.capsule_radius, mmap.beta, args.viscosity, gs)
        phi = occupancy(q_used, volumes, args.occupancy, args.concentration)
        m, f, sealed = mmap(abar, args.preinflation, np.maximum(ca, 1e-300), args.below_map)
        g = reduced_conductance(g0, phi, m, sealed)
        p, q = solve(pn, phase, g, 1.0)
        q_t = throat_flows(pn.conns, g, p) * dp
    flowing = q_used > 0
    blocking = (phi > 0) & (sealed | (m > 1.0 + args.blocking_threshold))
    open_blocking = blocking & ~sealed
    lo, hi = mmap.ca_range

    def share(mask):
        return float((mask & flowing).sum() / flowing.sum())

    return {
        "modulus": gs,
        "ca_s_min": float(ca[flowing].min()), "ca_s_median": float(np.median(ca[flowing])),
        "ca_s_max": float(ca[flowing].max()),
        "throats_with_flow": int(flowing.sum()), "occupancy_mean": float(phi[flowing].mean()),
        "fraction_blocking": share(blocking), "fraction_sealed": share(sealed & (phi > 0)),
        "fraction_radius_ratio_below_map": share(abar < mmap.radius_ratios[0]),
        "fraction_radius_ratio_above_map": share(abar > mmap.radius_ratios[-1]),
        "fraction_ca_s_below_map": share(ca < lo), "fraction_ca_s_above_map": share(ca > hi),
        "m_median_blocking": float(np.median(m[open_blocking])) if open_blocking.any() else None,
        "f_median_blocking": float(np.median(f[open_blocking])) if open_blocking.any() else None,
        "q_unit": q,
    }


def table(results):
    """The readable table of the results."""
    lines = [f"{'Gs [N/m]':>10}  {'median Ca_s':>11}  {'blocking':>8}  {'sealed':>6}  {'K/K0':>8}"]
    for r in results:
        lines.append(f"{r['modulus']:10.3g}  {r['ca_s_median']:11.4g}  {r['fraction_blocking']:8.3f}  "
                     f"{r['fraction_sealed']:6.3f}  {r['k_over_k0']:8.5f}")
    return "\n".join(lines)


def plot(path, results, mu_v_median, title):
    """K/K0 against Gs (bottom) and the median throat Ca_s (top)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    gs = np.array([r["modulus"] for r in results])
    order = np.argsort(gs)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.semilogx(gs[order], np.array([r["k_over_k0"] for r in results])[order], "o-")
    ax.set_xlabel("surface shear modulus Gs [N/m]")
    ax.set_ylabel("K / K0")
    ax.set_title(title, fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    top = ax.secondary_xaxis("top", functions=(lambda g: mu_v_median / np.maximum(g, 1e-300),
                                               lambda c: mu_v_median / np.maximum(c, 1e-300)))
    top.set_xlabel("median throat Ca_s")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def parse(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--map", default=DEFAULT_MAP, help="the mobility map CSV (default: data/mobility_map.csv)")
    ap.add_argument("--scene", default="capillary", choices=sorted(SCENES), help="the map's scene (default capillary)")
    ap.add_argument("--law", default="hooke", help="membrane law of the map (default hooke)")
    ap.add_argument("--beta", type=float, default=None, help="the map's beta (default: the scene/law's only one)")
    ap.add_argument("--shape", type=int, nargs=3, default=[10, 10, 10], metavar="N", help="pores per axis (flow along x)")
    ap.add_argument("--spacing", type=float, default=100e-6, help="pore spacing Lc [m] (default 100e-6)")
    ap.add_argument("--throat-radius", type=float, default=10e-6, help="median throat radius [m] (default 10e-6)")
    ap.add_argument("--throat-sigma", type=float, default=0.25, help="log standard deviation of the throat radii (0.25)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the throat radii (default 1)")
    ap.add_argument("--viscosity", type=float, default=1e-3, help="liquid viscosity mu [Pa s] (default 1e-3)")
    ap.add_argument("--velocity", type=float, default=1e-3, help="injection (Darcy) velocity U [m/s] (default 1e-3)")
    ap.add_argument("--capsule-radius", type=float, default=17e-6, help="capsule radius a [m] (default 17e-6)")
    ap.add_argument("--preinflation", type=float, default=0.1, help="capsule preinflation alpha (default 0.1)")
    ap.add_argument("--modulus", type=float, nargs="+", default=[1e-5, 3e-5, 1e-4, 3e-4, 1e-3],
                    help="surface shear modulus Gs [N/m], one value or several to sweep")
    occ = ap.add_mutually_exclusive_group()
    occ.add_argument("--occupancy", type=float, default=None,
                     help="fraction of time a throat with flow holds a capsule, 0..1 (default 1)")
    occ.add_argument("--concentration", type=float, default=None,
                     help="capsule number concentration C [1/m^3]: phi_t = min(1, C V_t)")
    ap.add_argument("--below-map", choices=["ramp", "free"], default="ramp", help="a_bar below the map (default ramp)")
    ap.add_argument("--passes", type=int, default=1, help="solves per modulus (>1: self-consistent flows; default 1)")
    ap.add_argument("--blocking-threshold", type=float, default=0.01, help="m - 1 above which a throat blocks (0.01)")
    ap.add_argument("--plot", metavar="PNG", help="plot K/K0 against Gs")
    ap.add_argument("--json", action="store_true", help="print the results as JSON")
    args = ap.parse_args(argv)
    if args.occupancy is None and args.concentration is None:
        args.occupancy = 1.0
    bad = []
    if args.occupancy is not None and not 0.0 <= args.occupancy <= 1.0:
        bad.append("--occupancy must be in [0, 1]")
    if args.concentration is not None and not args.concentration >= 0.0:
        bad.append("--concentration must be >= 0")
    positive = ["spacing", "throat_radius", "viscosity", "velocity", "capsule_radius"]
    bad += [f"--{n.replace('_', '-')} must be > 0" for n in positive if not getattr(args, n) > 0]
    if not args.throat_sigma >= 0:
        bad.append("--throat-sigma must be >= 0")
    if any(not g > 0 for g in args.modulus):
        bad.append("--modulus values must be > 0")
    if min(args.shape) < 2:
        bad.append("--shape needs at least 2 pores per axis")
    if args.passes < 1:
        bad.append("--passes must be >= 1")
    if bad:
        ap.error("; ".join(bad))
    args.scene = SCENES[args.scene]
    return args


def main(argv=None):
    args = parse(sys.argv[1:] if argv is None else argv)
    if not os.path.exists(args.map):
        print(f"pore_network.py: --map {args.map} does not exist (data/mobility_map.csv is built from the "
              "parameter sweeps by scripts/mobility_map.py); pass --map FILE", file=sys.stderr)
        return 2
    try:
        mmap = MobilityMap(read_map(args.map), args.scene, args.law, args.beta, args.map)
        network, results = study(args, mmap)
    except (MapError, OSError) as e:
        print(f"pore_network.py: {e}", file=sys.stderr)
        return 2
    out = {
        "openpnm_version": op.__version__,
        "map": {"path": args.map, "scene": mmap.scene, "law": mmap.law, "beta": mmap.beta,
                "radius_ratio": mmap.radius_ratios.tolist(), "preinflation": mmap.preinflations.tolist(),
                "ca_s": list(mmap.ca_range), "nodes": mmap.counts},
        "capsule": {"radius": args.capsule_radius, "preinflation": args.preinflation, "law": args.law},
        "flow": {"viscosity": args.viscosity, "velocity": args.velocity, "occupancy": args.occupancy,
                 "concentration": args.concentration, "passes": args.passes,
                 "below_map": args.below_map},
        "network": network,
        "results": results,
    }
    if args.plot:
        plot(args.plot, results, network["mu_v_median"],
             f"{mmap.scene}/{mmap.law}, a = {args.capsule_radius:g} m, alpha = {args.preinflation:g}, "
             f"{'x'.join(map(str, args.shape))} pores")
    if args.json:
        print(json.dumps(out, indent=1, allow_nan=False))
    else:
        n = network
        print(f"{mmap.scene}/{mmap.law} (beta {mmap.beta}), {'x'.join(map(str, args.shape))} pores, "
              f"{n['throats']} throats, median throat radius {n['throat_radius_median']:.3g} m, "
              f"K0 = {n['k0']:.4g} m^2, U = {args.velocity:g} m/s")
        occ = (f"occupancy {args.occupancy:g}" if args.concentration is None
               else f"concentration {args.concentration:g} /m^3")
        print(f"capsules: a = {args.capsule_radius:g} m (median a/r_t "
              f"{args.capsule_radius / n['throat_radius_median']:.3g}), alpha = {args.preinflation:g}, {occ}")
        print(table(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
