"""Flows in time: start-up, stopping, a step in the rate and any boundary rate given as a
function of time, in the annular and split-bottom cells (:func:`transient_cell`,
:func:`transient_split_bottom`), the linear-shear column (:func:`transient_linear_shear`)
and cells from meshes (:func:`transient_mesh_cell`). All go through one code path,
:func:`run_transient` on the cell's :class:`~granular_fluidity.fem.forms.Discretization`,
integrated by :func:`~granular_fluidity.solve.transient.integrate` (the method and its
options are described there, the equations in docs/model.md).

The protocols are inputs of that one path:

* **start-up from rest**: ``start=None`` (u = 0, the seed fluidity
  ``TimeOptions.seed_fluidity``) and the default ``drive`` (1 from t = 0 on);
* **stopping**: ``start=`` a steady or transient solution, ``drive=lambda t: 0.0``;
* **a step in the rate**: ``start=`` the steady solution at the old rate,
  ``drive=lambda t: new / old``;
* **a rate as a function of time**: any ``drive(t)``, e.g. ``lambda t: min(1.0, t / 0.1)``;
* **rates per boundary**: ``drive={"inner": f, "floor[1]": g}``, one function of time per
  moving boundary (the others keep their rates);
* **until steady**: ``until_steady=True``: the run stops once the state's rate of change is
  below ``TimeOptions.steady_tol``, and a steady solve from its last state gives
  ``TransientSolution.steady``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from .._validate import InputError, check_bool, check_instance, check_int, check_positive
from ..cells.annular import PAPER_OMEGA, PAPER_RI, PAPER_RO, PAPER_RS, AnnularCell
from ..cells.mesh_cell import MeshCell
from ..fem.discretize import discretize_annular, discretize_column
from ..fem.discretize_mesh import check_element, discretize_mesh_cell
from ..fem.forms import Discretization
from ..model.guards import Guards
from ..model.materials import GLASS_BEADS, GRAVITY, Material
from ..results.solution import Solution
from ..results.transient import TransientSolution
from ..solve.coupled import solve_coupled
from ..solve.drive import BoundaryDrive, Drive
from ..solve.options import SolverOptions
from ..solve.transient import TIME_FORM, TimeOptions, check_time_form, integrate
from .arguments import resolve_guards, resolve_options
from .linear_shear import column_params, linear_shear_args
from .mesh_cells import mesh_cell_params
from .split_bottom import cell_extras, cell_params, check_cell_args, split_bottom_args

__all__ = [
    "run_transient",
    "transient_cell",
    "transient_linear_shear",
    "transient_mesh_cell",
    "transient_split_bottom",
]

#: What a run may start from: rest (None), or a solution on the same mesh.
Start = Solution | TransientSolution | None


def _start_state(disc: Discretization, start: Start) -> tuple[np.ndarray, np.ndarray] | None:
    """The nodal (u, s) of ``start`` (a steady solution, or the last state of a flow in time)
    on ``disc``'s mesh; an InputError naming ``start`` if it lies on another mesh."""
    if start is None:
        return None
    if isinstance(start, TransientSolution):
        other, u, s = start.disc, start.u[-1], start.s[-1]
    elif isinstance(start, Solution):
        other, u, s = start.disc, start.u, start.s
    else:
        raise InputError(
            f"start must be a Solution, a TransientSolution or None (rest), got "
            f"{type(start).__name__}"
        )
    X, Y = disc.basis.doflocs, other.basis.doflocs
    if X.shape != Y.shape or not np.allclose(X, Y, rtol=0.0, atol=1e-12 * np.max(np.abs(X))):
        raise InputError(
            f"start must be a solution on the same mesh ({disc.N} nodes), got one on another "
            f"mesh ({other.N} nodes)"
        )
    return u.copy(), s.copy()


def run_transient(
    disc: Discretization,
    t_end: float,
    *,
    start: Start = None,
    drive: Drive | None = None,
    options: SolverOptions | None = None,
    time_options: TimeOptions | None = None,
    until_steady: bool = False,
    cell: AnnularCell | None = None,
    mesh_cell: MeshCell | None = None,
    params: dict | None = None,
    **run: Any,
) -> TransientSolution:
    """The flow in time on ``disc`` (every cell kind's one path); the arguments are those of
    :func:`transient_cell`, with ``cell``, ``mesh_cell`` and ``params`` passed on to the
    result, and ``run``, the keywords that only
    :func:`~granular_fluidity.solve.transient.integrate` uses (``save_times``, ``progress``,
    ``checkpoint``, ``checkpoint_every``, ``checkpoint_seconds``, ``resume``), to it. With
    ``until_steady`` and a steady end, a steady solve
    (:func:`~granular_fluidity.solve.coupled.solve_coupled`, the exact problem) from the last
    state, at the boundary rates of ``drive`` at ``t_last``, gives
    ``TransientSolution.steady`` (None at rest, every rate 0 and no load along the flow,
    whose steady fluidity is g = 0)."""
    until_steady = check_bool("until_steady", until_steady)
    opt = resolve_options(options)
    topt = (
        TimeOptions()
        if time_options is None
        else check_instance("time_options", time_options, TimeOptions)
    )
    result = integrate(
        disc,
        t_end,
        start=_start_state(disc, start),
        drive=drive,
        options=opt,
        time_options=topt,
        until_steady=until_steady,
        **run,
    )
    params = {**(params or {}), "t_end_s": float(t_end), "t0_s": disc.material.t0}
    steady = None
    if until_steady and result.steady:
        bd = BoundaryDrive(disc, drive)
        t_last = float(result.t[-1])
        u_D = bd.values(t_last)
        # at rest (no wall moves and no load along the flow) the steady fluidity is g = 0
        if np.any(u_D != 0.0) or disc.body_force is not None:
            final = (
                disc
                if bd.is_constant
                else dataclasses.replace(disc, u_D=u_D, boundaries=bd.boundaries(t_last))
            )
            u = result.u[-1].copy()
            u[final.dirichlet] = final.u_D
            # Newton from the steady end state at once: the Picard sweeps of a start are for
            # starts far from the solution (an interpolated coarse level, a guess)
            at_once = dataclasses.replace(
                opt, strategy=dataclasses.replace(opt.strategy, picard_sweeps=0)
            )
            out = solve_coupled(final, at_once, (u, result.s[-1].copy()))
            steady = Solution(final, out, cell=cell, mesh_cell=mesh_cell, params=params)
    return TransientSolution(
        disc, result, cell=cell, mesh_cell=mesh_cell, params=params, steady=steady
    )


def transient_cell(
    cell: AnnularCell,
    d: float,
    t_end: float,
    *,
    material: Material = GLASS_BEADS,
    form: str = TIME_FORM,
    h: float | None = None,
    guards: Guards | None = None,
    options: SolverOptions | None = None,
    time_options: TimeOptions | None = None,
    G: float = GRAVITY,
    start: Start = None,
    drive: Drive | None = None,
    until_steady: bool = False,
    save_times: Sequence[float] | None = None,
    **run: Any,
) -> TransientSolution:
    """The flow in time in an :class:`~granular_fluidity.cells.annular.AnnularCell`, with the
    ``"dynamic2014"`` fluidity equation and its time scale ``material.t0``.

    Parameters
    ----------
    cell : AnnularCell
        Geometry (m) and boundary motion; the rates are ``drive(t)`` times the cell's.
    d : float
        Grain diameter in m, > 0.
    t_end : float
        End time, s, > 0 (with ``until_steady``, the latest end).
    material : Material
        Default :data:`GLASS_BEADS` (its time scale ``t0``:
        :class:`~granular_fluidity.model.materials.Material`).
    form : str
        The fluidity equation: only ``"dynamic2014"`` (the default) has a time derivative;
        ``"pnas2013"`` is an InputError.
    h : float, optional
        Element size in m (default 0.25 d); one mesh, no nested iteration.
    guards : Guards, optional
        The model's regularizations, as in the steady solve.
    options : SolverOptions, optional
        The Newton iteration of each step (its test, its strategy) and of the final steady
        solve; ``raise_on_failure`` (default True) makes a failed run raise
        :class:`~granular_fluidity.SolverError`, else it returns ``success=False`` with a
        warning.
    time_options : TimeOptions, optional
        Tolerances, step limits, the seed fluidity of a start from rest and the steady test.
    G : float
        Gravitational acceleration in m/s^2, > 0.
    start : Solution, TransientSolution or None
        The state at t = 0: a solution on the same mesh (a steady one, or the last state of a
        flow in time), or None for rest.
    drive : callable or mapping, optional
        ``drive(t)``: the factor on every boundary rate at time t (s); or
        ``{boundary name: drive_b}``, one factor per moving boundary (``"inner"``,
        ``"outer"``, ``"floor[k]"``; the others keep factor 1); default 1.
    until_steady : bool
        Stop at a steady state and solve the steady problem from it.
    save_times : sequence of float, optional
        The times at which to save the state (default: every accepted step).
    **run
        ``progress``, ``checkpoint``, ``checkpoint_every``, ``checkpoint_seconds`` and
        ``resume`` of :func:`~granular_fluidity.solve.transient.integrate`.

    Returns
    -------
    TransientSolution
    """
    d, h, guards, opt, G = check_cell_args(cell, d, material, form, h, guards, options, G)
    check_time_form(form)
    disc = discretize_annular(cell, material, d, h=h, form=TIME_FORM, guards=guards, G=G)
    params = cell_params(cell, d, h, TIME_FORM, guards)
    cell_extras(params, cell, guards)
    return run_transient(
        disc,
        t_end,
        start=start,
        drive=drive,
        options=opt,
        time_options=time_options,
        until_steady=until_steady,
        save_times=save_times,
        cell=cell,
        params=params,
        **run,
    )


def transient_split_bottom(
    H: float,
    d: float,
    t_end: float,
    *,
    Ri: float = PAPER_RI,
    Rs: float = PAPER_RS,
    Ro: float = PAPER_RO,
    Omega: float = PAPER_OMEGA,
    guards: Guards | None = None,
    **kwargs: Any,
) -> TransientSolution:
    """The flow in time in a split-bottom cell (the geometry of
    :func:`~granular_fluidity.flows.split_bottom.solve_split_bottom`, SI); the other keywords
    are :func:`transient_cell`'s. Its snapshots and steady solution fit the surface flow
    (``fit_erf``)."""
    cell = split_bottom_args(H, d, Ri, Rs, Ro, Omega)
    out = transient_cell(cell, d, t_end, guards=resolve_guards(guards), **kwargs)
    return out


def transient_linear_shear(
    t_end: float,
    depth: float = 10e-3,
    d: float = 1e-3,
    *,
    p_top: float | None = None,
    V: float | None = None,
    G: float = GRAVITY,
    material: Material = GLASS_BEADS,
    form: str = TIME_FORM,
    h: float | None = None,
    guards: Guards | None = None,
    **kwargs: Any,
) -> TransientSolution:
    """The flow in time of linear shear with gravity: the column of
    :func:`~granular_fluidity.flows.linear_shear.solve_linear_shear` (same arguments and
    defaults, SI; ``drive(t)`` multiplies the plate speed ``V``); the other keywords are
    :func:`transient_cell`'s. ``u`` is ``v / V`` and the nodes are the heights
    ``disc.basis.doflocs[0]`` above the fixed bottom (m)."""
    depth, d, p_top, V, G, h = linear_shear_args(depth, d, p_top, V, G, material, form, h)
    check_time_form(form)
    guards = resolve_guards(guards)
    disc = discretize_column(
        depth, material, d, h=h, V=V, p_top=p_top, G=G, form=TIME_FORM, guards=guards
    )
    params = column_params(depth, d, h, V, p_top, G, TIME_FORM, guards)
    return run_transient(disc, t_end, params=params, **kwargs)


def transient_mesh_cell(
    cell: MeshCell,
    d: float,
    t_end: float,
    *,
    material: Material = GLASS_BEADS,
    element: str | None = None,
    refine: int = 0,
    guards: Guards | None = None,
    G: float = GRAVITY,
    **kwargs: Any,
) -> TransientSolution:
    """The flow in time in a :class:`~granular_fluidity.cells.mesh_cell.MeshCell` (its mesh
    refined ``refine`` times, as
    :func:`~granular_fluidity.flows.mesh_cells.solve_mesh_cell`); the other keywords are
    :func:`transient_cell`'s."""
    check_instance("cell", cell, MeshCell)
    d = check_positive("d", d, unit="m")
    check_instance("material", material, Material)
    G = check_positive("G", G, unit="m/s^2")
    name = check_element(cell, element)
    refine = check_int("refine", refine, 0, 8)
    guards = resolve_guards(guards)
    disc = discretize_mesh_cell(
        cell, material, d, element=name, form=TIME_FORM, guards=guards, G=G, refine=refine
    )
    params = mesh_cell_params(cell, d, cell.h / 2**refine, TIME_FORM, name, refine, guards)
    return run_transient(disc, t_end, mesh_cell=cell, params=params, **kwargs)
