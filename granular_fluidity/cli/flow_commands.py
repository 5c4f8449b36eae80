"""The subcommands that solve the paper's cells: ``split-bottom``, ``deep``, ``annular-shear``
and ``linear-shear``."""

from __future__ import annotations

import argparse
from typing import Any

from .common import (
    check_out,
    material_json,
    material_of,
    outdir,
    save_fig,
    solver_options,
    write_json,
    wrote,
)
from .parser import MATERIAL_FLAGS, UserError, build_parser

__all__ = ["annular_shear_command", "deep_command", "linear_shear_command", "split_bottom_command"]


#: The split-bottom flags that change the answer besides d, H and the form, as they appear in
#: the output file names when they differ from their defaults (``--h-over-d`` as ``h``).
_NAMED_FLAGS = {"Ri": "Ri", "Rs": "Rs", "Ro": "Ro", "Omega": "Omega", "h_over_d": "h"}


def _differs(args: argparse.Namespace) -> str:
    """The part of a split-bottom run's file names that tells it from the default cell: each
    flag that changes the answer and differs from its default (the cell's radii and drive,
    the mesh, the material), as ``_<name><value>``, so that runs of different cells into one
    directory never replace each other's files; empty for the paper's cell."""

    defaults = vars(build_parser().parse_args(["split-bottom"]))
    names = {**_NAMED_FLAGS, **{m: m for m in MATERIAL_FLAGS}}
    return "".join(
        f"_{label}{getattr(args, flag):g}"
        for flag, label in names.items()
        if getattr(args, flag) != defaults[flag]
    )


def split_bottom_command(args: argparse.Namespace) -> int:
    """The ``split-bottom`` subcommand on the parsed ``args``; returns the exit status."""
    from .. import solve_split_bottom
    from ..numerics.newton import SolverError
    from ..plotting.fields import plot_omega_rz

    check_out(args)
    d = args.d * 1e-3
    material = material_of(args)
    stem = f"split_bottom_d{args.d:g}_H{args.H:g}_{args.form}" + _differs(args)
    cell = {
        "H": args.H * 1e-3,
        "d": d,
        "Ri": args.Ri * 1e-3,
        "Rs": args.Rs * 1e-3,
        "Ro": args.Ro * 1e-3,
        "Omega": args.Omega,
        "form": args.form,
        "h": args.h_over_d * d,
    }
    try:
        sol = solve_split_bottom(**cell, material=material, options=solver_options(args))
    except SolverError as err:
        # the failed solve's record, where the result would have gone: what was asked, what
        # happened, and each Newton step's record
        path = outdir(args) / f"{stem}.json"
        record = {
            "success": False,
            "converged": False,
            "message": str(err),
            "iterations": len(err.history),
            "case_SI": cell,
            "material": material_json(material, d),
            "history": err.history,
        }
        write_json(path, record)
        print(f"wrote {path} (the record of the failed solve)")
        raise
    print(sol.summary())
    out = outdir(args)
    write_json(out / f"{stem}.json", {**sol.to_dict(), "material": material_json(material, d)})
    save_fig(plot_omega_rz(sol), out / f"{stem}.png")
    sol.save(out / f"{stem}.vtu")
    print(f"wrote {out / stem}.json, .png, .vtu")
    return 0


def deep_command(args: argparse.Namespace) -> int:
    """The ``deep`` subcommand on the parsed ``args``; returns the exit status."""
    from ..flows.height_sweeps import deep_split_bottom_sweep
    from ..plotting.axes import figure_grid
    from ..plotting.fields import plot_omega_rz
    from ..plotting.surface import plot_omega_p

    if not args.Rs < args.Ro:
        raise UserError(f"--Rs must be below --Ro = {args.Ro:g} mm, got {args.Rs:g}")
    material = material_of(args)
    out = outdir(args)
    d = args.d * 1e-3
    Rs = args.Rs * 1e-3
    opt = solver_options(args)
    points: list[dict[str, Any]] = []
    sols, names = [], []
    stem = f"deep_Rs{args.Rs:g}_d{args.d:g}_{args.form}"
    n = len(args.H)
    for k, H in enumerate(args.H, 1):
        print(
            f"[{k}/{n}] deep split-bottom cell Rs = {args.Rs:g} mm, H = {H:g} mm "
            f"(H/Rs = {H / args.Rs:.3f})",
            flush=True,
        )
        (p,) = deep_split_bottom_sweep(
            Rs,
            [H * 1e-3],
            d,
            Ro=args.Ro * 1e-3,
            Omega=args.Omega,
            h=args.h_over_d * d,
            form=args.form,
            material=material,
            options=opt,
            keep_solutions=True,
        )
        sol = p.solution
        assert sol is not None  # keep_solutions=True
        print(
            f"  {sol.message}, {sol.iterations_text}, {sol.wall_time:.1f} s, "
            f"{sol.disc.N} nodes: omega_p = {p.omega_p:.4f}, torque on the rotating part "
            f"{p.torque_rotating:.4g} N m",
            flush=True,
        )
        vtu = f"{stem}_H{H:g}.vtu"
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
        "h_m": args.h_over_d * d,
        "form": args.form,
        "material": material_json(material, d),
        "points": points,
        "solutions": [s.to_dict() for s in sols],
    }
    write_json(out / f"{stem}.json", summary)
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
    check_out(args)
    d = args.d * 1e-3
    material = material_of(args)
    res = solve_annular_shear(
        Ri=args.Ri * 1e-3,
        Ro=args.Ro * 1e-3,
        H=args.H * 1e-3,
        d=d,
        Omega=args.Omega,
        material=material,
        form=args.form,
        h=args.h_over_d * d,
        G=args.G,
        options=solver_options(args),
    )
    sol = res.solution
    print(
        f"annular shear Ri = {args.Ri:g} mm, Ro = {args.Ro:g} mm, H = {args.H:g} mm, "
        f"d = {args.d:g} mm, Omega = {args.Omega:g} rad/s: {sol.message}, "
        f"{sol.iterations_text}, {sol.wall_time:.2f} s"
    )
    print(
        f"decay length of v_theta/(Omega Ri): {res.decay_length:.3f} d at mid-height, "
        f"{res.decay_length_surface:.3f} d at the surface"
    )
    summary = sol.to_dict()
    summary.update(
        {
            "G_m_s2": args.G,
            "material": material_json(material, d),
            "torque_inner_wall_Nm": sol.torque("rotating"),
            "decay_length_mid_d": res.decay_length,
            "decay_length_surface_d": res.decay_length_surface,
            "fit_window_v_over_wall_speed": list(res.fit_window),
            "distance_from_inner_wall_mid_d": res.x_mid,
            "v_over_wall_speed_mid": res.v_mid,
            "distance_from_inner_wall_surface_d": res.x_surface,
            "v_over_wall_speed_surface": res.v_surface,
        }
    )
    out = outdir(args)
    stem = f"annular_shear_d{args.d:g}_{args.form}"
    write_json(out / f"{stem}.json", summary)
    save_fig(plot_annular_shear(res), out / f"{stem}.png")
    sol.save(out / f"{stem}.vtu")
    wrote(out, [f"{stem}.json", f"{stem}.png", f"{stem}.vtu"])
    return 0


def linear_shear_command(args: argparse.Namespace) -> int:
    """The ``linear-shear`` subcommand on the parsed ``args``; returns the exit status."""
    from ..flows.linear_shear import solve_linear_shear
    from ..plotting.shear import plot_linear_shear

    check_out(args)
    d = args.d * 1e-3
    depth = args.depth * 1e-3
    h = None if args.h_over_d is None else args.h_over_d * d
    V = None if args.V is None else args.V * 1e-3
    material = material_of(args)
    res = solve_linear_shear(
        depth,
        d,
        p_top=args.p_top,
        V=V,
        G=args.G,
        material=material,
        form=args.form,
        h=h,
        options=solver_options(args),
    )
    sol = res.solution
    print(
        f"linear shear depth = {args.depth:g} mm, d = {args.d:g} mm, p_top = "
        f"{res.p_top:.4g} Pa, V = {res.V * 1e3:.4g} mm/s, G = {args.G:g} m/s^2: "
        f"{sol.message}, {sol.iterations_text}, {sol.wall_time:.2f} s"
    )
    print(
        f"shear stress {res.tau:.4g} Pa, mu at the plate {res.mu_plate:.4f}, decay length "
        f"of v/V {res.decay_length:.3f} d"
    )
    summary = sol.to_dict()
    summary.update(
        {
            "material": material_json(material, d),
            "tau_Pa": res.tau,
            "mu_plate": res.mu_plate,
            "decay_length_d": res.decay_length,
            "fit_window_v_over_V": list(res.fit_window),
            "depth_below_plate_d": res.y,
            "v_over_V": res.v,
            "g_per_s": res.g,
            "mu": res.mu,
            "P_Pa": res.P,
        }
    )
    out = outdir(args)
    stem = f"linear_shear_d{args.d:g}_depth{args.depth:g}_{args.form}"
    write_json(out / f"{stem}.json", summary)
    save_fig(plot_linear_shear(res), out / f"{stem}.png")
    sol.save(out / f"{stem}.vtu")
    wrote(out, [f"{stem}.json", f"{stem}.png", f"{stem}.vtu"])
    return 0
