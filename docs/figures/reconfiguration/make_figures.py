"""Figures and numbers of docs/reconfiguration.md from saved results.

Usage (from the repository root, after the `comanip compare ... --out RUNS/<scenario>` commands
of docs/reconfiguration.md, "Reproduce")::

    python docs/figures/reconfiguration/make_figures.py RUNS OUT numbers.json

(OUT: docs/figures/reconfiguration). It draws the composite figures from the saved results,
copies three of the figures `comanip` itself wrote (load_shares, object_mass) and writes every
number the note quotes to a JSON file.
"""

from __future__ import annotations

import itertools
import json
import shutil
import sys
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from comanip.results import compute_metrics, load_result

RUNS = Path(sys.argv[1])  # directory with <scenario>/<controller>/ results
OUT = Path(sys.argv[2])  # docs/figures/reconfiguration
OUT.mkdir(parents=True, exist_ok=True)
G = 9.81
STYLE = {"paper": ("C0", "-"), "fixed": ("C1", "-"), "oracle": ("C2", "-")}


def load(scenario: str, controller: str):
    return load_result(RUNS / scenario / controller)


def e_pos(r):
    return np.maximum(np.linalg.norm(r.error[:, :3], axis=1), 1e-14)


def save(fig: Figure, name: str) -> None:
    path = OUT / f"{name}.png"
    fig.savefig(path, dpi=90)
    print(f"{path}: {path.stat().st_size // 1024} KB")


def extra_vertical(r, i, k):
    """Extra vertical tip force (N) robot i's link-2 gravity model gives at sample k:
    g (Δ(m r_x) cos q2 - Δ(m r_z) sin q2) / (L2 cos q2), L2 = 1 m (docs/reconfiguration.md)."""
    th = r.theta_hat_bodies[i][k, 2]
    true = r.extras[f"theta_true_bodies_{i}"][2]
    q2 = r.q[i][k, 4]
    d_mrx, d_mrz = th[1] - true[1], th[3] - true[3]
    return G * (d_mrx * np.cos(q2) - d_mrz * np.sin(q2)) / np.cos(q2)


numbers: dict[str, object] = {}

# ---------------------------------------------------------------- N = 3, 4, 6
fig = Figure(figsize=(8.0, 4.0), layout="constrained")
ax = fig.add_subplot()
table = []
for c, (name, n) in enumerate([("three_robots", 3), ("four_robots", 4), ("six_robots", 6)]):
    for ctrl, ls in (("paper", "-"), ("fixed", "--")):
        r = load(name, ctrl)
        k = slice(None, None, 10)
        ax.semilogy(r.t[k], e_pos(r)[k], color=f"C{c}", ls=ls, lw=1.0, label=f"N = {n}, {ctrl}")
        m = compute_metrics(r)["error"]["position"]
        table.append((n, ctrl, m["rms"], m["max_abs"], m["rms_last_2s"], r.wall_time_s))
    # geometry over the run (paper): axle midpoints and footprints
    r = load(name, "paper")
    s = np.linspace(0.0, 1.0, 41)[:, None]
    worst_axle, worst_foot = np.inf, np.inf
    for kk in range(0, r.n_samples, 500):
        segs, axles = [], []
        for i in range(n):
            q = r.q[i][kk]
            a = q[:2]
            h = np.array([np.cos(q[2]), np.sin(q[2])])
            lat = 0.5 * np.array([-h[1], h[0]])
            segs.append([(a - lat, a + lat), (a, a + h)])
            axles.append(a)
        for i, j in itertools.combinations(range(n), 2):
            worst_axle = min(worst_axle, float(np.linalg.norm(axles[i] - axles[j])))
            for p, qq in itertools.product(segs[i], segs[j]):
                P = p[0] + s * (p[1] - p[0])
                Q = qq[0] + s * (qq[1] - qq[0])
                worst_foot = min(
                    worst_foot, float(np.min(np.linalg.norm(P[:, None] - Q[None], axis=2)))
                )
    numbers[f"geometry_{n}"] = {"min_axle_m": worst_axle, "min_footprint_m": worst_foot}
ax.set_xlabel("t [s]")
ax.set_ylabel("|e_pos| [m]")
ax.grid(True, which="both", alpha=0.3)
ax.legend(fontsize="small", ncol=3)
ax.set_title("N robots on a grasp circle, slow brahmi2013 path (20 s + 2 s hold)")
save(fig, "n_robots_errors")
numbers["n_robots"] = table

# ---------------------------------------------------------------- one of three fails
fig = Figure(figsize=(9.0, 7.0), layout="constrained")
(a1, a2), (a3, a4) = fig.subplots(2, 2)
ref = load("three_robots", "paper")
for ctrl in ("paper", "fixed", "oracle"):
    r = load("three_robots_one_fails", ctrl)
    colour, _ = STYLE[ctrl]
    k = slice(None, None, 10)
    a1.semilogy(r.t[k], e_pos(r)[k], color=colour, lw=1.0, label=ctrl)
    z = (r.t >= 4.95) & (r.t <= 5.35)
    a2.semilogy(r.t[z], e_pos(r)[z], color=colour, lw=1.0, label=ctrl)
a1.semilogy(ref.t[::10], e_pos(ref)[::10], "k:", lw=1.0, label="paper, no failure")
z = (ref.t >= 4.95) & (ref.t <= 5.35)
a2.semilogy(ref.t[z], e_pos(ref)[z], "k:", lw=1.0, label="paper, no failure")
r = load("three_robots_one_fails", "paper")
for i in range(3):
    a3.plot(r.t[z], r.grasp_wrenches[z, i, 2], color=f"C{i + 3}", lw=1.2, label=f"robots[{i}] f_z")
    a3.plot(r.t[z], r.extras["f_d"][z, i, 2], color=f"C{i + 3}", lw=0.8, ls="--")
    a4.plot(r.t[::10], r.zeta[i][::10, 0], color=f"C{i + 3}", lw=1.0, label=f"robots[{i}] v")
for ax in (a1, a2, a3, a4):
    ax.axvline(5.0, color="#c0392b", lw=0.9)
    ax.axvline(5.02, color="#c0392b", lw=0.9, ls=":")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_xlabel("t [s]")
a1.set_ylabel("|e_pos| [m]")
a2.set_ylabel("|e_pos| [m] (zoom)")
a3.set_ylabel("f_z on the object [N] (dashed: f_d)")
a4.set_ylabel("platform speed v [m/s]")
a1.legend(fontsize="small")
a3.legend(fontsize="small")
a4.legend(fontsize="small")
a1.set_title("tracking error", fontsize="medium")
a2.set_title("around the failure (release 5 s, detected 5.02 s)", fontsize="medium")
a3.set_title("paper: vertical grasp forces (zoom)", fontsize="medium")
a4.set_title("paper: platform speeds (robots[1] brakes)", fontsize="medium")
fig.suptitle("three_robots_one_fails: robots[1] lets go at t = 5 s")
save(fig, "one_fails")
fails = {}
for ctrl in ("paper", "fixed", "oracle"):
    fails[ctrl] = compute_metrics(load("three_robots_one_fails", ctrl))
numbers["one_fails_events"] = {c: m["events"] for c, m in fails.items()}
numbers["one_fails_error"] = {c: m["error"]["position"] for c, m in fails.items()}
numbers["one_fails_final_speed"] = [float(r.zeta[i][-1, 0]) for i in range(3)]
numbers["one_fails_arm_drift"] = float(
    np.max(np.abs(r.q[1][-1, 3:] - r.q[1][int(np.flatnonzero(r.t >= 5.0)[0]), 3:]))
)
numbers["three_robots_paper_error"] = compute_metrics(ref)["error"]["position"]

# ---------------------------------------------------------------- payload triples
fig = Figure(figsize=(9.0, 6.5), layout="constrained")
a1, a2 = fig.subplots(2, 1, sharex=True)
for ctrl in ("paper", "fixed", "oracle"):
    r = load("payload_triples", ctrl)
    a1.semilogy(r.t[::5], e_pos(r)[::5], color=STYLE[ctrl][0], lw=1.0, label=ctrl)
r = load("payload_triples", "paper")
m_hat = r.theta_hat_object[:, 0]
extra = np.array([[extra_vertical(r, i, k) for i in range(2)] for k in range(r.n_samples)])
believed = m_hat + extra.sum(axis=1) / G
a2.plot(r.t, m_hat, "C0-", lw=1.2, label="m̂_o (object estimate)")
a2.plot(r.t, believed, "C3-", lw=1.2, label="m̂_o + weight the robots' link-2 models add (÷ g)")
a2.step([0, 4, 12], [1, 3, 3], "k-", where="post", lw=1.0, label="true mass")
for i in range(2):
    a2.plot(
        r.t,
        r.theta_hat_bodies[i][:, 2, 1],
        color=f"C{i + 4}",
        lw=1.0,
        ls="--",
        label=f"robots[{i}] link 2 (m r_x)^ [kg·m] (true 0.5)",
    )
for ax in (a1, a2):
    ax.axvline(4.0, color="#7d3c98", lw=0.9)
    ax.grid(True, which="both", alpha=0.3)
a1.set_ylabel("|e_pos| [m]")
a1.legend(fontsize="small")
a2.set_ylabel("kg (or kg·m)")
a2.set_xlabel("t [s]")
a2.legend(fontsize="small", loc="center right")
fig.suptitle("payload_triples: true object mass ×3 at t = 4 s (the controller is not told)")
save(fig, "payload_triples")
pt = {c: compute_metrics(load("payload_triples", c)) for c in ("paper", "fixed", "oracle")}
k4 = int(np.flatnonzero(r.t >= 4.0)[0])
numbers["payload_triples"] = {
    "error": {c: m["error"]["position"] for c, m in pt.items()},
    "error_z": {c: m["error"]["z"] for c, m in pt.items()},
    "events": {c: m["events"] for c, m in pt.items()},
    "m_hat_at_4": float(m_hat[k4 - 1]),
    "m_hat_end": float(m_hat[-1]),
    "m_hat_at_4_5": float(m_hat[int(np.flatnonzero(r.t >= 4.5)[0])]),
    "believed_end": float(believed[-1]),
    "believed_before": float(believed[k4 - 1]),
    "link2_mrx_end": [float(r.theta_hat_bodies[i][-1, 2, 1]) for i in range(2)],
    "link2_mrx_before": [float(r.theta_hat_bodies[i][k4 - 1, 2, 1]) for i in range(2)],
    "ratio_last2s_fixed_over_paper": pt["fixed"]["error"]["position"]["rms_last_2s"]
    / pt["paper"]["error"]["position"]["rms_last_2s"],
}

# ---------------------------------------------------------------- join midway
fig = Figure(figsize=(9.0, 6.5), layout="constrained")
a1, a2 = fig.subplots(2, 1, sharex=True)
for ctrl, ls in (("paper", "-"), ("fixed", "--")):
    r = load("join_midway", ctrl)
    fz = r.grasp_wrenches[:, :, 2]
    with np.errstate(invalid="ignore", divide="ignore"):
        share = fz / fz.sum(axis=1, keepdims=True)
    for i in range(3):
        a1.plot(
            r.t[::10],
            share[::10, i],
            color=f"C{i + 3}",
            ls=ls,
            lw=1.0,
            label=f"robots[{i}], {ctrl}",
        )
r = load("join_midway", "paper")
for i in range(3):
    a2.plot(
        r.t,
        r.theta_hat_bodies[i][:, 2, 1],
        color=f"C{i + 3}",
        lw=1.0,
        label=f"robots[{i}] link 2 (m r_x)^ (true 0.5 kg·m)",
    )
a2.plot(r.t, r.theta_hat_object[:, 0], "C0-", lw=1.0, label="m̂_o (true 1 kg)")
for ax in (a1, a2):
    ax.axvline(6.0, color="#1e8449", lw=0.9)
    ax.grid(True, alpha=0.3)
a1.axhline(1 / 3, color="k", lw=0.6)
a1.set_ylabel("f_z,i / Σ f_z (measured)")
a1.legend(fontsize="small", ncol=2)
a2.set_ylabel("estimate [kg] or [kg·m]")
a2.set_xlabel("t [s]")
a2.legend(fontsize="small")
fig.suptitle("join_midway: robots[2] attaches at t = 6 s")
save(fig, "join_midway")
jm = {c: compute_metrics(load("join_midway", c)) for c in ("paper", "fixed", "oracle")}
numbers["join"] = {c: m["events"] for c, m in jm.items()}
numbers["join_error"] = {c: m["error"]["position"] for c, m in jm.items()}
numbers["join_gap"] = load("join_midway", "paper").meta["events"][0].get("gap")
kk = r.n_samples - 1
numbers["join_extra_vertical_end"] = [float(extra_vertical(r, i, kk)) for i in range(3)]
numbers["join_mrx_at_6"] = [
    float(r.theta_hat_bodies[i][int(np.flatnonzero(r.t >= 6.0)[0]) - 1, 2, 1]) for i in range(3)
]
numbers["join_mrx_end"] = [float(r.theta_hat_bodies[i][-1, 2, 1]) for i in range(3)]

# ---------------------------------------------------------------- CLI figures, copied
for scen, ctrl, fig_name, out in [
    ("three_robots_one_fails", "paper", "load_shares", "one_fails_load_shares"),
    ("join_midway", "paper", "load_shares", "join_midway_load_shares_paper"),
    ("payload_triples", "paper", "object_mass", "payload_triples_object_mass"),
]:
    src = RUNS / scen / ctrl / "figures" / f"{fig_name}.png"
    shutil.copy(src, OUT / f"{out}.png")
    (OUT / f"{out}.png").chmod(0o644)  # comanip writes through mkstemp (0600)
    print(OUT / f"{out}.png", (OUT / f"{out}.png").stat().st_size // 1024, "KB")

Path(sys.argv[3]).write_text(json.dumps(numbers, indent=1, default=float) + "\n")
