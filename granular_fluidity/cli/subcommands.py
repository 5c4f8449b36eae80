"""The subcommands of ``granular-fluidity``: the line each has in the list of subcommands
and the description of its ``--help`` (:data:`SUBCOMMANDS`, which the parser reads)."""

from __future__ import annotations

from .calibrate_help import CALIBRATE_DESCRIPTION

__all__ = ["SUBCOMMANDS"]

#: The subcommands: name -> (its line in the list of subcommands, the description of its
#: ``--help``).
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "split-bottom": (
        "shallow or deep split-bottom cell (Figs. 1-3)",
        "One split-bottom cell: inner wall and floor r < Rs fixed, "
        "outer wall and floor r > Rs rotating at Omega, free top.",
    ),
    "deep": (
        "deep split-bottom cells without inner wall: omega_p vs H/Rs (Fig. 3)",
        "Split-bottom cells with no inner wall (Ri = 0), one per "
        "fill height; reports omega_p = omega(r=0, z=H).",
    ),
    "annular-shear": (
        "annular shear: velocity decay from the rotating inner wall (Fig. 4A)",
        "Rough inner wall rotating at Omega, rough fixed outer "
        "wall, smooth floor, free top (Losert et al.'s cell).",
    ),
    "linear-shear": (
        "linear shear with gravity under a moving plate (Fig. 4B)",
        "A planar layer on a fixed rough bottom, sheared by a "
        "rough plate moving at V and pressing with p_top.",
    ),
    "sweep": (
        "table of shallow split-bottom cells: R_c and W vs H and d (Fig. 2); or the "
        "split-bottom and mesh cells of a cases file",
        "Every (d, H) with H/d >= 5 in a shallow split-bottom cell (--d, --H and "
        "the cell, solver and material flags), or the cases of a file (--cases, SI units): "
        "split-bottom cells and mesh cells, mixed. One JSON per case under DIR/cases (a rerun "
        "resumes), then the records, the table of R_c and W of the split-bottom cases and "
        "their W-H plot.",
    ),
    "run": (
        "a cell described by a case file (TOML): a mesh file or a "
        "named shape, conditions by tag, material, solver, outputs",
        "Solve the mesh cell of a TOML case file (SI units; see "
        "granular_fluidity.workflows.case_file for its sections) and write "
        "the outputs it asks for.",
    ),
    "incline": (
        "a layer on a rough incline: its flow, Froude number and stopping height",
        "An infinite layer of thickness H on a rough plane inclined at theta, free surface on "
        "top: the velocity and fluidity through the depth, the surface and mean velocities, "
        "the Froude number, and the stopping height H_stop(theta) of the dynamic2014 form.",
    ),
    "transient": (
        "the flow in time of a split-bottom cell: start-up from rest, or stopping",
        "A split-bottom cell (as split-bottom) in time, with the dynamic2014 fluidity "
        "equation: started from rest at the cell's rate, or stopped from its steady flow; "
        "until t_end or a steady state. Writes the run's record (saved times and states, "
        "steps, kinetic energy); optionally checkpoints to resume from.",
    ),
    "calibrate": (
        "fit material parameters (A, mu_s, ...) to measured surface flows in a CSV file",
        CALIBRATE_DESCRIPTION,
    ),
}
