"""Flows down a rough incline: the stopping height H_stop(theta) of the dynamic2014 form beside
the glass-bead fit, and the flow rule Fr against H / H_stop for several angles beside
Pouliquen's Fr = beta H / H_stop, for both fluidity forms (g = 0 at the base).

Writes ``incline.json`` (every number of the figure, with the run's date, commit, machine and
command) and ``incline.png`` to ``--out`` (default ``benchmarks/results``)::

    python benchmarks/bench_incline.py

With ``--section`` it computes instead the stopping height of a chute of finite width with rough
side walls (the cross-section's eigenproblem, flows/incline_section.py) against the width at
two angles, beside the closed form and the infinite layer, prints the table and writes
``incline_section.json``::

    python benchmarks/bench_incline.py --section

With ``--heap`` it computes the heap flow between rough side walls (flows/heap.py, Jop,
Forterre & Pouliquen 2005): the flowing layer's thickness against the width W at a fixed flow
rate per unit width, with the exponent of a power-law fit, and the angle against the flow rate
at one width; it prints the tables and writes ``incline_heap.json``::

    python benchmarks/bench_incline.py --heap
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import subprocess
import sys
import time

import numpy as np

from granular_fluidity import GLASS_BEADS, GRAVITY, h_stop, solve_incline
from granular_fluidity.flows.heap import solve_heap
from granular_fluidity.flows.incline_section import SECTION_ELEMENTS, h_stop_chute
from granular_fluidity.flows.pouliquen import pouliquen_glass_beads

TABLE_DEG = (21.0, 21.5, 22.0, 23.0, 24.0, 25.0, 26.0, 28.0, 30.0, 32.0)
FLOW_DEG = (22.0, 24.0, 26.0, 28.0)
H_RATIOS = (1.05, 1.25, 1.5, 2.0, 3.0, 5.0, 8.0, 12.0, 20.0)
FORMS = ("dynamic2014", "pnas2013")
SECTION_DEG = (22.0, 26.0)
SECTION_W_OVER_D = (5.0, 7.0, 10.0, 12.0, 15.0, 20.0, 30.0, 50.0, 100.0)
HEAP_D = 1e-3  # m: the heap's lengths are quoted in grain diameters
HEAP_W_OVER_D = (10.0, 15.0, 20.0, 30.0, 40.0)
HEAP_Q = 1.0  # flow rate per unit width in units of d sqrt(G d)
HEAP_Q_SWEEP = (0.3, 1.0, 3.0)
HEAP_Q_WIDTH = 20.0  # W / d of the angle against the flow rate


def commit() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True
        )
        return out.stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def h_stop_table(d: float) -> list[dict]:
    fit = pouliquen_glass_beads()
    rows = []
    for deg in TABLE_DEG:
        theta = math.radians(deg)
        rows.append(
            {
                "theta_deg": deg,
                "model_h_stop_over_d": h_stop(theta, d) / d,
                "fit_h_stop_over_d": fit.h_stop(theta, d) / d,
            }
        )
    return rows


def flow_rule(d: float) -> list[dict]:
    rows = []
    for deg in FLOW_DEG:
        theta = math.radians(deg)
        hs = h_stop(theta, d)
        excess = math.tan(theta) - GLASS_BEADS.mu_s
        for ratio in H_RATIOS:
            H = ratio * hs
            for form in FORMS:
                t0 = time.perf_counter()
                res = solve_incline(theta, H, d, form=form)
                rows.append(
                    {
                        "theta_deg": deg,
                        "form": form,
                        "H_over_h_stop": ratio,
                        "H_over_d": H / d,
                        "froude": res.froude,
                        # the local (Bagnold) value of the same layer, mu = mu_s + b I
                        "froude_local": 0.4
                        * math.sqrt(GLASS_BEADS.phi)
                        * excess
                        * (H / d)
                        / GLASS_BEADS.b,
                        "u_surface_over_u_mean": res.u_surface / res.u_mean,
                        "newton_steps": res.iterations,
                        "wall_time_s": time.perf_counter() - t0,
                    }
                )
    return rows


def section_table(d: float) -> list[dict]:
    """H_stop / d of a chute with rough walls and g = 0 at the base against its width, with
    the closed form (pi/2) A d / sqrt(dmu - (pi A d / W)^2) and the infinite layer's."""
    A, mu_s = GLASS_BEADS.A, GLASS_BEADS.mu_s
    rows = []
    for deg in SECTION_DEG:
        theta = math.radians(deg)
        excess = math.tan(theta) - mu_s
        for w in SECTION_W_OVER_D:
            t0 = time.perf_counter()
            hs = h_stop_chute(theta, d, w * d)
            wall = time.perf_counter() - t0
            left = excess - (math.pi * A / w) ** 2
            closed = 0.5 * math.pi * A / math.sqrt(left) if left > 0 else math.inf
            rows.append(
                {
                    "theta_deg": deg,
                    "width_over_d": w,
                    "critical_width_over_d": math.pi * A / math.sqrt(excess),
                    # null (JSON) where the chute is too narrow to flow at any depth
                    "h_stop_over_d": hs / d if math.isfinite(hs) else None,
                    "closed_form_over_d": closed if math.isfinite(closed) else None,
                    "infinite_layer_over_d": h_stop(theta, d) / d,
                    "wall_time_s": wall,
                }
            )
    return rows


def provenance() -> dict:
    return {
        "date": datetime.date.today().isoformat(),
        "commit": commit(),
        "machine": (
            f"{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}"
        ),
        "command": "python benchmarks/bench_incline.py " + " ".join(sys.argv[1:]),
    }


def main_section(d: float, out: str) -> int:
    rows = section_table(d)
    result = {
        **provenance(),
        "d_m": d,
        "material": "GLASS_BEADS",
        "walls": "rough",
        "base": "dirichlet",
        "element": "P2",
        "n_elements": SECTION_ELEMENTS,
        "section_table": rows,
    }
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "incline_section.json"), "w") as fh:
        json.dump(result, fh, indent=1, allow_nan=False)

    def num(x: float | None) -> str:
        return f"{'inf':>9s}" if x is None else f"{x:9.4f}"

    for r in rows:
        print(
            f"theta {r['theta_deg']:4.1f} deg  W/d {r['width_over_d']:6.1f}  "
            f"(critical {r['critical_width_over_d']:.3f})  H_stop/d {num(r['h_stop_over_d'])}  "
            f"closed form {num(r['closed_form_over_d'])}  "
            f"infinite layer {r['infinite_layer_over_d']:.4f}  ({r['wall_time_s']:.2f} s)"
        )
    return 0


def heap_row(q: float, w: float) -> dict:
    """One heap flow (h = d, the default depth 2 W): q = Q / (d sqrt(G d)), w = W / d."""
    d = HEAP_D
    scale = d * math.sqrt(GRAVITY * d)
    t0 = time.perf_counter()
    res = solve_heap(q * scale, w * d, d)
    return {
        "Q_over_d_sqrt_Gd": q,
        "width_over_d": w,
        "theta_deg": math.degrees(res.theta),
        "tan_theta_minus_mu_s": math.tan(res.theta) - GLASS_BEADS.mu_s,
        "thickness_over_d": res.thickness / d,
        "u_surface_over_sqrt_Gd": res.u_surface / math.sqrt(GRAVITY * d),
        "flux_over_Q_minus_1": res.flux / res.Q - 1.0,
        "flow_solves": res.iterations,
        "converged": res.converged,
        "wall_time_s": time.perf_counter() - t0,
    }


def main_heap(out: str) -> int:
    widths = [heap_row(HEAP_Q, w) for w in HEAP_W_OVER_D]
    rates = [heap_row(q, HEAP_Q_WIDTH) for q in HEAP_Q_SWEEP if q != HEAP_Q]
    rates.append(next(r for r in widths if r["width_over_d"] == HEAP_Q_WIDTH))
    rates.sort(key=lambda r: r["Q_over_d_sqrt_Gd"])
    lw = np.log([r["width_over_d"] for r in widths])
    lt = np.log([r["thickness_over_d"] for r in widths])
    exponent = float(np.polyfit(lw, lt, 1)[0])
    result = {
        **provenance(),
        "d_m": HEAP_D,
        "material": "GLASS_BEADS",
        "form": "pnas2013",
        "walls": "rough",
        "element": "Q2, h = d",
        "depth": "2 W",
        "thickness": "depth at the centre where v falls to 0.1 of the surface velocity",
        "thickness_against_width": widths,
        "thickness_exponent": exponent,
        "angle_against_flux": rates,
    }
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "incline_heap.json"), "w") as fh:
        json.dump(result, fh, indent=1, allow_nan=False)
    for r in widths + rates:
        print(
            f"Q/(d sqrt(Gd)) {r['Q_over_d_sqrt_Gd']:5.2f}  W/d {r['width_over_d']:5.1f}  "
            f"theta {r['theta_deg']:.4f} deg  thickness/d {r['thickness_over_d']:.4f}  "
            f"u_s/sqrt(Gd) {r['u_surface_over_sqrt_Gd']:.4f}  ({r['flow_solves']} solves, "
            f"{r['wall_time_s']:.1f} s)"
        )
    print(f"thickness ~ W^{exponent:.3f}")
    return 0


def slopes(rows: list[dict]) -> list[dict]:
    """Per angle and form, the least-squares slope of Fr against H / H_stop through the
    origin over H / H_stop >= 3 (Pouliquen's beta is such a slope)."""
    out = []
    for deg in FLOW_DEG:
        for form in FORMS:
            sel = [
                r
                for r in rows
                if r["theta_deg"] == deg and r["form"] == form and r["H_over_h_stop"] >= 3
            ]
            x = np.array([r["H_over_h_stop"] for r in sel])
            y = np.array([r["froude"] for r in sel])
            out.append({"theta_deg": deg, "form": form, "beta": float(x @ y / (x @ x))})
    return out


def plot(result: dict, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fit = pouliquen_glass_beads()
    d = result["d_m"]
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.4))
    deg = np.linspace(20.95, 33.0, 300)
    ax1.semilogy(
        deg,
        [h_stop(math.radians(t), d) / d for t in deg],
        "-",
        label="dynamic2014, linear stability ($g = 0$ at the base)",
    )
    ax1.semilogy(
        deg,
        [fit.h_stop(math.radians(t), d) / d for t in deg],
        "--",
        label=r"glass-bead fit ($\theta_1$ = 20.9°, $\theta_2$ = 32.76°, $L$ = 1.56 $d$)",
    )
    tab = result["h_stop_table"]
    ax1.semilogy(
        [r["theta_deg"] for r in tab], [r["model_h_stop_over_d"] for r in tab], "o", color="C0"
    )
    ax1.set_xlabel(r"$\theta$ (degrees)")
    ax1.set_ylabel(r"$H_{stop} / d$")
    ax1.set_ylim(0.3, 300)
    ax1.legend(fontsize=8)
    ax1.set_title("stopping height")
    markers = {"dynamic2014": "o-", "pnas2013": "s:"}
    for i, t in enumerate(FLOW_DEG):
        for form in FORMS:
            sel = [r for r in result["flow_rule"] if r["theta_deg"] == t and r["form"] == form]
            ax2.plot(
                [r["H_over_h_stop"] for r in sel],
                [r["froude"] for r in sel],
                markers[form],
                color=f"C{i}",
                ms=4,
                label=f"{form}, {t:g}°",
            )
    x = np.array([0.0, max(H_RATIOS)])
    ax2.plot(x, fit.beta * x, "k--", label=rf"Pouliquen, Fr = {fit.beta} $H/H_{{stop}}$")
    ax2.set_xlabel(r"$H / H_{stop}(\theta)$ (model $H_{stop}$)")
    ax2.set_ylabel(r"Fr = $\bar u / \sqrt{G H \cos\theta}$")
    ax2.legend(fontsize=7, ncol=2)
    ax2.set_title("flow rule")
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=os.path.join(os.path.dirname(__file__), "results"))
    ap.add_argument("--d", type=float, default=None, help="grain diameter, m (default: the fit's)")
    ap.add_argument(
        "--section",
        action="store_true",
        help="the stopping height of a chute of finite width instead (incline_section.json)",
    )
    ap.add_argument(
        "--heap",
        action="store_true",
        help="the heap flow between rough side walls instead (incline_heap.json)",
    )
    args = ap.parse_args(argv)
    d = pouliquen_glass_beads().d if args.d is None else args.d
    if args.heap:
        return main_heap(args.out)
    if args.section:
        return main_section(d, args.out)
    t0 = time.perf_counter()
    rows = flow_rule(d)
    result = {
        **provenance(),
        "d_m": d,
        "material": "GLASS_BEADS",
        "base": "dirichlet",
        "h_stop_table": h_stop_table(d),
        "flow_rule": rows,
        "flow_rule_slopes": slopes(rows),
        "wall_time_s": time.perf_counter() - t0,
    }
    os.makedirs(args.out, exist_ok=True)
    with open(os.path.join(args.out, "incline.json"), "w") as fh:
        json.dump(result, fh, indent=1)
    plot(result, os.path.join(args.out, "incline.png"))
    for r in result["h_stop_table"]:
        print(
            f"theta {r['theta_deg']:5.1f} deg  model H_stop/d {r['model_h_stop_over_d']:8.3f}"
            f"  fit {r['fit_h_stop_over_d']:8.3f}"
        )
    for s in result["flow_rule_slopes"]:
        print(f"theta {s['theta_deg']:5.1f} deg  {s['form']:12s} beta {s['beta']:.4f}")
    print(f"wall time {result['wall_time_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
