"""The subcommands that solve the paper's cells: ``split-bottom``, ``deep``, ``annular-shear``
and ``linear-shear``."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from .common import (
    failure_recorded,
    flow_inputs,
    material_json,
    material_of,
    named_flags,
    outdir,
    save_fig,
    solver_options,
    split_bottom_si,
    write_flow_files,
    wrote,
)
from .parser import UserError

if TYPE_CHECKING:
    from matplotlib.figure import Figure, SubFigure

    from ..model.materials import Material

__all__ = [
    "NAMED_FLAGS",
    "annular_shear_command",
    "deep_command",
    "linear_shear_command",
    "split_bottom_command",
]


#: Per subcommand, the flags that change the answer besides those its file names always hold
#: (d and the form; split-bottom's H, deep's R_s, linear-shear's depth), with their labels in
#: the names (``--h-over-d`` as ``h``): :func:`~granular_fluidity.cli.common.named_flags`
#: adds each one, and each material flag, that differs from its default. Deep's H (the
#: list of fill heights) names its JSON and PNG; each height's .vtu has its own H.
NAMED_FLAGS: dict[str, dict[str, str]] = {
    "split-bottom": {"Ri": "Ri", "Rs": "Rs", "Ro": "Ro", "Omega": "Omega", "h_over_d": "h"},
    "deep": {"Ro": "Ro", "Omega": "Omega", "h_over_d": "h"},
    "annular-shear": {
        "Ri": "Ri",
        "Ro": "Ro",
        "H": "H",
        "Omega": "Omega",
        "G": "G",
        "h_over_d": "h",
    },
    "linear-shear": {"p_top": "ptop", "V": "V", "G": "G", "h_over_d": "h"},
}


def _solved(
    args: argparse.Namespace,
    stem: str,
    solve: Callable[..., Any],
    cell: dict[str, Any],
    material: Material,
) -> Any:
    """``solve(**cell)`` with the material and the solver options of the flags; a solve that
    fails leaves its record (``cell`` as ``case_SI``) in ``<stem>.json``."""
    mat = material_json(material, cell["d"])
    with failure_recorded(args, f"{stem}.json", case_SI=cell, material=mat):
        return solve(**cell, material=material, options=solver_options(args))


def _shear_report(
    args: argparse.Namespace,
    stem: str,
    res: Any,
    flow: str,
    profile: str,
    record: dict[str, Any],
    fig: Figure | SubFigure,
) -> None:
    """What a shear subcommand prints and writes for its result ``res``: ``flow`` (the flow
    and its inputs) with the status and the wall time (s) of the solve ``res.solution``, then
    ``profile`` (what the velocity profile shows); the JSON ``record``, the figure ``fig``
    and the fields (:func:`~granular_fluidity.cli.common.write_flow_files`)."""
    sol = res.solution
    print(f"{flow}: {sol.status_text}, {sol.wall_time:.2f} s")
    print(profile)
    write_flow_files(args, stem, record, fig, sol)


def split_bottom_command(args: argparse.Namespace) -> int:
    """The ``split-bottom`` subcommand on the parsed ``args``; returns the exit status."""
    from .. import solve_split_bottom
    from ..plotting.fields import plot_omega_rz

    d, material, mat = flow_inputs(args)
    stem = f"split_bottom_d{args.d:g}_H{args.H:g}_{args.form}"
    stem += named_flags(args, NAMED_FLAGS["split-bottom"])
    cell = {**split_bottom_si(args, d), "form": args.form, "h": args.h_over_d * d}
    sol = _solved(args, stem, solve_split_bottom, cell, material)
    print(sol.summary())
    record = {**sol.to_dict(), "material": mat}
    write_flow_files(args, stem, record, plot_omega_rz(sol), sol)
    return 0


def deep_command(args: argparse.Namespace) -> int:
    """The ``deep`` subcommand on the parsed ``args``; returns the exit status."""
    from ..flows.height_sweeps import deep_split_bottom_sweep
    from ..plotting.axes import figure_grid
    from ..plotting.fields import plot_omega_rz
    from ..plotting.surface import plot_omega_p
    from ..workflows.record_file import write_record

    if not args.Rs < args.Ro:
        raise UserError(f"--Rs must be below --Ro = {args.Ro:g} mm, got {args.Rs:g}")
    material = material_of(args)
    out = outdir(args)
    d = args.d * 1e-3
    Rs = args.Rs * 1e-3
    opt = solver_options(args)
    points: list[dict[str, Any]] = []
    sols, names = [], []
    cell_name = f"deep_Rs{args.Rs:g}_d{args.d:g}_{args.form}" + named_flags(
        args, NAMED_FLAGS["deep"]
    )
    stem = cell_name + named_flags(args, {"H": "H"})
    mat = material_json(material, d)
    cell = {
        "Ri": 0.0,
        "Rs": Rs,
        "Ro": args.Ro * 1e-3,
        "Omega": args.Omega,
        "d": d,
        "h": args.h_over_d * d,
        "form": args.form,
    }
    n = len(args.H)
    for k, H in enumerate(args.H, 1):
        print(
            f"[{k}/{n}] deep split-bottom cell Rs = {args.Rs:g} mm, H = {H:g} mm "
            f"(H/Rs = {H / args.Rs:.3f})",
            flush=True,
        )
        # a failed height's record holds the heights solved before it, under "points"
        inputs = {"case_SI": {**cell, "H": H * 1e-3}, "material": mat, "points": points}
        with failure_recorded(args, f"{stem}.json", **inputs):
            (p,) = deep_split_bottom_sweep(
                Rs,
                [H * 1e-3],
                d,
                Ro=cell["Ro"],
                Omega=args.Omega,
                h=cell["h"],
                form=args.form,
                material=material,
                options=opt,
                keep_solutions=True,
            )
        sol = p.solution
        assert sol is not None  # keep_solutions=True
        print(
            f"  {sol.status_text}, {sol.wall_time:.1f} s, "
            f"{sol.disc.N} nodes: omega_p = {p.omega_p:.4f}, torque on the rotating part "
            f"{p.torque_rotating:.4g} N m",
            flush=True,
        )
        vtu = f"{cell_name}_H{H:g}.vtu"
        sol.save(out / vtu)
        names.append(vtu)
        sols.append(sol)
        points.append(
            {
                "Rs_m": p.Rs,
                "H_m": p.H,
                "H_over_Rs": p.H_over_Rs,
                "omega_p": p.omega_p,
                "converged": p.converged,
                "iterations": p.iterations,
                "wall_time_s": p.wall_time,
                "torque_rotating_Nm": p.torque_rotating,
                "message": p.message,
                "h_m": p.h,
            }
        )
    print("   H (mm)   H/Rs    omega_p")
    for q in points:
        print(f"  {q['H_m'] * 1e3:7.2f}  {q['H_over_Rs']:6.3f}  {q['omega_p']:8.4f}")
    summary = {
        "case": "deep_split_bottom",
        "Ri_m": 0.0,
        "Rs_m": Rs,
        "Ro_m": args.Ro * 1e-3,
        "Omega_rad_s": args.Omega,
        "d_m": d,
        "h_m": cell["h"],
        "form": args.form,
        "material": mat,
        "points": points,
        "solutions": [s.to_dict() for s in sols],
    }
    write_record(out / f"{stem}.json", summary)
    ncol = n + (1 if n > 1 else 0)
    fig, axes = figure_grid(1, ncol, figsize=(5.5 * ncol, 4.6))
    for ax, sol in zip(axes[0], sols):
        plot_omega_rz(sol, ax=ax)
    if n > 1:
        plot_omega_p(points, ax=axes[0, -1])
    save_fig(fig, out / f"{stem}.png")
    wrote(out, [f"{stem}.json", f"{stem}.png", *names])
    return 0


def annular_shear_command(args: argparse.Namespace) -> int:
    """The ``annular-shear`` subcommand on the parsed ``args``; returns the exit status."""
    from ..flows.annular_shear import solve_annular_shear
    from ..plotting.shear import plot_annular_shear

    if not args.Ri < args.Ro:
        raise UserError(f"--Ro must be above --Ri = {args.Ri:g} mm, got {args.Ro:g}")
    d, material, mat = flow_inputs(args)
    stem = f"annular_shear_d{args.d:g}_{args.form}" + named_flags(
        args, NAMED_FLAGS["annular-shear"]
    )
    cell = {
        "Ri": args.Ri * 1e-3,
        "Ro": args.Ro * 1e-3,
        "H": args.H * 1e-3,
        "d": d,
        "Omega": args.Omega,
        "form": args.form,
        "h": args.h_over_d * d,
        "G": args.G,
    }
    res = _solved(args, stem, solve_annular_shear, cell, material)
    _shear_report(
        args,
        stem,
        res,
        f"annular shear Ri = {args.Ri:g} mm, Ro = {args.Ro:g} mm, H = {args.H:g} mm, "
        f"d = {args.d:g} mm, Omega = {args.Omega:g} rad/s",
        f"decay length of v_theta/(Omega Ri): {res.decay_length:.3f} d at mid-height, "
        f"{res.decay_length_surface:.3f} d at the surface",
        {**res.to_dict(), "G_m_s2": args.G, "material": mat},
        plot_annular_shear(res),
    )
    return 0


def linear_shear_command(args: argparse.Namespace) -> int:
    """The ``linear-shear`` subcommand on the parsed ``args``; returns the exit status."""
    from ..flows.linear_shear import solve_linear_shear
    from ..plotting.shear import plot_linear_shear

    d, material, mat = flow_inputs(args)
    stem = f"linear_shear_d{args.d:g}_depth{args.depth:g}_{args.form}"
    stem += named_flags(args, NAMED_FLAGS["linear-shear"])
    cell = {
        "depth": args.depth * 1e-3,
        "d": d,
        "p_top": args.p_top,
        "V": None if args.V is None else args.V * 1e-3,
        "G": args.G,
        "form": args.form,
        "h": None if args.h_over_d is None else args.h_over_d * d,
    }
    res = _solved(args, stem, solve_linear_shear, cell, material)
    _shear_report(
        args,
        stem,
        res,
        f"linear shear depth = {args.depth:g} mm, d = {args.d:g} mm, p_top = "
        f"{res.p_top:.4g} Pa, V = {res.V * 1e3:.4g} mm/s, G = {args.G:g} m/s^2",
        f"shear stress {res.tau:.4g} Pa, mu at the plate {res.mu_plate:.4f}, decay length "
        f"of v/V {res.decay_length:.3f} d",
        {**res.to_dict(), "material": mat},
        plot_linear_shear(res),
    )
    return 0
