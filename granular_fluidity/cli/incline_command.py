"""The ``incline`` subcommand: a layer on a rough incline (:func:`~granular_fluidity.flows.
incline.solve_incline`), its flow and its stopping height."""

from __future__ import annotations

import argparse
import math

from .common import failure_recorded, flow_inputs, named_flags, write_flow_files

__all__ = ["INCLINE_NAMED_FLAGS", "incline_command"]

#: The flags of ``incline`` that enter its file names when they differ from their defaults
#: (besides theta, H, d and the form, always named).
INCLINE_NAMED_FLAGS = {"base": "base", "G": "G", "h_over_d": "h"}


def incline_command(args: argparse.Namespace) -> int:
    """The ``incline`` subcommand on the parsed ``args``; returns the exit status."""
    from ..flows.incline import h_stop, solve_incline
    from ..plotting.shear import plot_incline

    d, material, mat = flow_inputs(args)
    theta = math.radians(args.theta)
    stem = f"incline_theta{args.theta:g}_H{args.H:g}_d{args.d:g}_{args.form}"
    stem += named_flags(args, INCLINE_NAMED_FLAGS)
    cell = {
        "theta": theta,
        "H": args.H * 1e-3,
        "d": d,
        "form": args.form,
        "base": args.base,
        "G": args.G,
        "h": None if args.h_over_d is None else args.h_over_d * d,
    }
    with failure_recorded(args, f"{stem}.json", case_SI=cell, material=mat):
        res = solve_incline(**cell, material=material)
    stop = h_stop(theta, d, material=material, base=args.base)
    stop_text = (
        "none (the rest state is unstable at any thickness)"
        if stop == 0.0
        else "infinite (at or below the angle of repose)"
        if math.isinf(stop)
        else f"{stop * 1e3:.4g} mm = {stop / d:.4g} d"
    )
    print(
        f"layer on a rough incline: theta = {args.theta:g} deg, H = {args.H:g} mm "
        f"= {res.H / d:.4g} d, d = {args.d:g} mm, {args.form}, base {args.base}: "
        f"{res.message}"
    )
    print(f"stopping height of the dynamic2014 form H_stop = {stop_text}")
    if res.flowing:
        print(
            f"surface velocity {res.u_surface * 1e3:.4g} mm/s, mean velocity "
            f"{res.u_mean * 1e3:.4g} mm/s, Froude number {res.froude:.4g}"
        )
    else:
        print("the layer does not flow (the rest state g = 0)")
    record = {**res.to_dict(), "h_stop_m": stop, "material": mat}
    write_flow_files(args, stem, record, plot_incline(res))
    return 0
