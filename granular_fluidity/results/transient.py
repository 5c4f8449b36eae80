"""The result of a flow in time (:class:`TransientSolution`): the saved times and states, the
integrator's outcome, the states as :class:`~granular_fluidity.results.solution.Solution`
snapshots, the steady solution a run ``until_steady`` ends with, the observables at every
saved time (torques or forces on the walls, omega_p, surface profiles, energies and powers:
:mod:`granular_fluidity.results.transient_observables`) and the files they are written to
(:mod:`granular_fluidity.results.transient_files`)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..cells.annular import AnnularCell
from ..fem.forms import Discretization
from ..solve.result import NewtonResult
from ..solve.time_step import mass_matrices
from ..solve.transient import TransientRun
from . import transient_files
from .solution import JsonRecord, Solution
from .transient_observables import (
    CellScales,
    cell_scales,
    cumulative_energy,
    dissipated_power,
    momentum_reactions,
    saved_rates,
    steps_are_saved,
)

__all__ = ["TransientSolution"]


class TransientSolution(JsonRecord):
    """A flow in time: the states at the saved times and how the integration went.

    Attributes
    ----------
    t : ndarray
        Saved times, s (0 first).
    u, s : ndarray
        Nodal states at those times, shape ``(len(t), N)``: the normalized velocity (omega in
        an annular cell, v/V in a planar one) and ``s = ln g``.
    success : bool
        Whether the run reached its end (``message`` says what ended it).
    steady : ~granular_fluidity.results.solution.Solution or None
        The steady solution solved from the last state of a run ``until_steady`` that reached
        a steady state; None otherwise.
    steps : list of dict
        One record per attempted time step (see
        :class:`~granular_fluidity.solve.transient.TransientRun`).
    params : dict
        The run's inputs (SI).
    nit : int
        Accepted time steps.
    rejected_steps : int
        Rejected time steps (failed error tests and Newton iterations).
    newton_iterations : int
        Newton steps of all attempted time steps.
    factorizations : int
        Sparse LU factorizations of the whole run (the final steady solve excluded).
    wall_time : float
        Wall time of the integration, s.

    ``nit``, ``rejected_steps``, ``newton_iterations``, ``factorizations`` and ``wall_time``
    describe the work, in the vocabulary of ``scipy.optimize.OptimizeResult`` and
    ``scipy.integrate.solve_ivp``.
    """

    def __init__(
        self,
        disc: Discretization,
        run: TransientRun,
        *,
        cell: AnnularCell | None = None,
        mesh_cell: Any = None,
        params: dict | None = None,
        steady: Solution | None = None,
    ) -> None:
        self.disc, self.run, self.cell, self.mesh_cell = disc, run, cell, mesh_cell
        self.params = dict(params or {})
        self.steady = steady
        self.t, self.u, self.s = run.t, run.u, run.s
        self.success = bool(run.success)
        self.message = run.message
        self.steps = run.steps
        # the work, as the run counted it
        self.nit = run.accepted_steps
        self.rejected_steps = run.rejected_steps
        self.newton_iterations = run.newton_iterations
        self.factorizations = run.linear_counts.factorizations
        self.wall_time = run.wall_time
        self._cache: dict[str, Any] = {}

    @property
    def g(self) -> np.ndarray:
        """Fluidity at the saved times, 1/s, shape ``(len(t), N)``."""
        with np.errstate(under="ignore"):
            return np.exp(self.s)

    # ------------------------------------------------------------ the states
    def snapshot(self, k: int) -> Solution:
        """The state at the saved time ``t[k]`` as a
        :class:`~granular_fluidity.results.solution.Solution` (fields, surface profile, erf
        fit, steady stress torques). It is a state of the flow in time, not a
        steady solution: its message says so and its ``iterations`` are 0. Its torques are
        those of the stress alone (the inertia of the material next to a wall is left out)."""
        k = int(k)
        if not -len(self.t) <= k < len(self.t):
            raise IndexError(f"k must be in [0, {len(self.t)}), got {k}")
        res = NewtonResult(
            u=self.u[k].copy(),
            s=self.s[k].copy(),
            converged=True,
            message=f"state at t = {self.t[k]:.6g} s of a flow in time",
            iterations=0,
        )
        return Solution(
            self.disc, res, cell=self.cell, params=self.params, mesh_cell=self.mesh_cell
        )

    def kinetic_energy(self) -> np.ndarray:
        """Kinetic energy at the saved times: J in an annular cell (the whole ring), J/m^2 in
        a planar column (per unit area of the plate), J/m in a planar mesh cell (per unit
        length). From the mass matrix ``M_u`` of the time step, ``u^T M_u u`` times ``pi
        Omega`` (annular: ``v = Omega r u``, volume ``2 pi r dr dz``) or ``V / 2`` (planar)."""
        if "ke" not in self._cache:
            mass = mass_matrices(self.disc, np.arange(0)).uu
            half = 0.5 * self.scales.power
            self._cache["ke"] = np.array([half * float(u @ (mass @ u)) for u in self.u])
        return self._cache["ke"].copy()

    # ------------------------------------------------------------ observables in time
    @property
    def scales(self) -> CellScales:
        """How reactions become torques or forces and powers in this cell, and their units."""
        if "scales" not in self._cache:
            self._cache["scales"] = cell_scales(self.disc, self.cell, self.mesh_cell)
        return self._cache["scales"]

    @property
    def saves_steps(self) -> bool:
        """Whether the saved times are the integrator's own steps (every accepted step saved,
        the default): then the rates, the reactions and the energy balance are those of the
        discrete equations the integrator solved."""
        return steps_are_saved(self.t, self.steps)

    def rates(self) -> np.ndarray:
        """``du/dt`` at the saved times (1/s), shape ``(len(t), N)``: the integrator's BDF
        derivatives where it saved every step, else the derivative of the quadratic through
        neighbouring saved states (see
        :func:`~granular_fluidity.results.transient_observables.saved_rates`)."""
        if "rates" not in self._cache:
            self._cache["rates"] = saved_rates(self.t, self.u, self.saves_steps)
        return self._cache["rates"].copy()

    def reactions(self, inertia: bool = True) -> np.ndarray:
        """Nodal momentum residual at the saved times, shape ``(len(t), N)``: at the wall
        nodes the reaction (N m per radian in an axisymmetric cell, N/m in a planar mesh cell,
        Pa in the column). ``inertia=True``: stress plus the mass term ``M_u du/dt``, the
        force the wall exerts on the material next to it; ``False``: the stress alone, as the
        steady solution and :meth:`snapshot` report it. The first saved state is the start,
        which no step solved: its reaction is its stress plus the mass term at the first
        step's rate, and its free rows are not zero."""
        key = f"reactions_{bool(inertia)}"
        if key not in self._cache:
            du = self.rates() if inertia else None
            self._cache[key] = momentum_reactions(self.disc, self.u, self.s, du)
        return self._cache[key].copy()

    def boundary_torques(self, inertia: bool = True) -> dict[str, np.ndarray]:
        """The torque (N m, axisymmetric cells), force per unit length (N/m, planar mesh
        cell) or force per unit area (Pa, the column's ``"bottom"`` and ``"top"``) that each
        rough boundary exerts on the material, at every saved time, by name (as
        :meth:`~granular_fluidity.results.solution.Solution.boundary_torques`:
        a node shared by two boundaries counts half in each). ``inertia=True`` (default)
        includes the inertia of the material next to the wall (:meth:`reactions`): it is the
        torque whose product with the wall's rate is :meth:`input_power`; ``False`` is the
        stress alone, the torque of :meth:`snapshot`, which differs from it while the flow
        accelerates."""
        R = self.reactions(inertia)
        f = self.scales.force
        return {name: f * (R[:, nodes] @ w) for name, (nodes, w, _) in self.disc.boundaries.items()}

    def torque(self, which: str = "rotating", inertia: bool = True) -> np.ndarray:
        """The torque or force of :meth:`boundary_torques` at every saved time, summed over
        ``which``: ``"rotating"`` (the boundaries with a nonzero prescribed rate), ``"fixed"``,
        ``"total"`` (the rate of change of the material's angular or linear momentum with
        ``inertia=True``), or one boundary's name."""
        T = self.boundary_torques(inertia)
        rates = {name: val for name, (_, _, val) in self.disc.boundaries.items()}
        if which in ("rotating", "fixed", "total"):
            keep = [k for k in T if which == "total" or (rates[k] != 0.0) == (which == "rotating")]
            return np.sum([T[k] for k in keep], axis=0) if keep else np.zeros(len(self.t))
        if which in T:
            return T[which]
        raise ValueError(
            f"which must be 'rotating', 'fixed', 'total' or one of {sorted(T)}, got {which!r}"
        )

    def input_power(self) -> np.ndarray:
        """The power the walls put into the material at the saved times (W in an
        axisymmetric cell, W/m in a planar mesh cell, W/m^2 in the column): the reaction of
        the full momentum residual (stress and inertia) at each wall node times the wall's
        velocity there, ``c u_D . r_D``."""
        R = self.reactions(True)
        D = self.disc.dirichlet
        return self.scales.power * np.sum(self.u[:, D] * R[:, D], axis=1)

    def dissipated_power(self) -> np.ndarray:
        """``int sigma : D dV = int (P/g) gamma_dot^2 dV`` at the saved times (units of
        :meth:`input_power`; g is the fluidity the viscosity sees, with the guards' floor).
        The fluidity equation does no work: only the stress does."""
        if "diss" not in self._cache:
            self._cache["diss"] = dissipated_power(self.disc, self.u, self.s, self.scales)
        return self._cache["diss"].copy()

    def energy_balance(self) -> dict[str, np.ndarray]:
        """The energy balance from ``t[0]`` to each saved time (J, J/m or J/m^2): ``work_in``
        (the time integral of :meth:`input_power`), ``dissipated`` (of
        :meth:`dissipated_power`), ``kinetic_change`` (``E(t) - E(t[0])``) and ``defect =
        work_in - dissipated - kinetic_change``. The integrals are trapezoidal over the saved
        times. On a run that saves each step, the powers obey the discrete balance exactly
        at every state and the defect is the quadrature's and the BDF derivative's error,
        second order in the step (it falls as ``u_tol^(2/3)``); from rest it starts below
        1e-3 of ``work_in`` at the default tolerances (tests/test_transient_results.py). With
        ``save_times`` the rates come from the saved states and the defect grows with their
        spacing."""
        t = self.t
        ke = self.kinetic_energy()
        w_in = cumulative_energy(t, self.input_power())
        w_d = cumulative_energy(t, self.dissipated_power())
        dke = ke - ke[0]
        return {
            "work_in": w_in,
            "dissipated": w_d,
            "kinetic_change": dke,
            "defect": w_in - w_d - dke,
        }

    def surface_profiles(self) -> tuple[np.ndarray, np.ndarray]:
        """``(r, omega)`` along the free surface at every saved time: r (m, sorted, as
        :meth:`~granular_fluidity.results.solution.Solution.surface_profile`)
        and omega, shape ``(len(t), len(r))``. Annular and mesh cells with a free surface
        only."""
        top = self.snapshot(0).surface_nodes()
        r = self.disc.basis.doflocs[0][top]
        return r.copy(), self.u[:, top].copy()

    @property
    def omega_p(self) -> np.ndarray:
        """``omega(r = 0, z = H)`` at every saved time: the rotation of the top centre point
        of a cell without inner wall (``Ri = 0``), as
        :attr:`Solution.omega_p <granular_fluidity.results.solution.Solution.omega_p>`."""
        cell = self.cell
        if cell is None:
            raise AttributeError("omega_p is defined for annular cells only")
        if cell.Ri != 0.0:
            raise ValueError(
                f"omega_p needs a cell without inner wall (Ri = 0), this one has Ri={cell.Ri!r}"
            )
        return self.surface_profiles()[1][:, 0]

    def observables(self) -> dict[str, np.ndarray]:
        """The time series of the observables, keyed with their units as the records are:
        ``t_s``; per boundary ``torque_<name>_Nm`` (``force_<name>_N_per_m`` in a planar mesh
        cell, ``stress_<name>_Pa`` in the column), with inertia; ``kinetic_energy_J``,
        ``input_power_W``, ``dissipated_power_W``, ``work_in_J``, ``dissipated_energy_J``
        (``_per_m`` or ``_per_m2`` suffixes in planar cells and the column); ``omega_p`` in
        a cell without inner wall."""
        sc = self.scales
        per = {"annular": "", "axisymmetric": "", "planar": "_per_m", "column": "_per_m2"}
        u = per[sc.kind]
        name = {"Nm": "torque", "N_per_m": "force", "Pa": "stress"}[sc.key]
        out: dict[str, np.ndarray] = {"t_s": self.t.copy()}
        for b, val in self.boundary_torques().items():
            out[f"{name}_{b}_{sc.key}"] = val
        bal = self.energy_balance()
        out[f"kinetic_energy_J{u}"] = self.kinetic_energy()
        out[f"input_power_W{u}"] = self.input_power()
        out[f"dissipated_power_W{u}"] = self.dissipated_power()
        out[f"work_in_J{u}"] = bal["work_in"]
        out[f"dissipated_energy_J{u}"] = bal["dissipated"]
        if self.cell is not None and self.cell.Ri == 0.0:
            out["omega_p"] = self.omega_p
        return out

    # ------------------------------------------------------------ output
    def to_dict(self) -> dict:
        """The run as a JSON-ready dict: its outcome and work, the saved times (``t_s``, s),
        the nodal ``u`` and ``s`` at each, the step records, the inputs (SI), and the steady
        solution's :meth:`~granular_fluidity.results.solution.Solution.to_dict`
        (``steady``) if there is one."""
        out: dict[str, Any] = {
            "success": self.success,
            "message": self.message,
            "steady_reached": self.run.steady,
            "steps": self.nit,
            "rejected_steps": self.rejected_steps,
            "newton_iterations": self.newton_iterations,
            "linear_counts": self.run.linear_counts.as_dict(),
            "wall_time_s": self.wall_time,
            "nodes": int(self.disc.N),
            "t_s": self.t.tolist(),
            "u": self.u.tolist(),
            "s": self.s.tolist(),
            "step_records": [dict(r) for r in self.steps],
        }
        out.update(self.params)
        out["observables"] = {k: v.tolist() for k, v in self.observables().items()}
        if self.steady is not None:
            out["steady"] = self.steady.to_dict()
        return out

    def save_vtu_series(self, target: str | Path) -> Path:
        """Write the state at every saved time as a VTU file (meshio) and a ParaView
        collection (``.pvd``) indexing them by time, which ParaView opens as one animated
        data set.

        Parameters
        ----------
        target : str or Path
            An existing directory (the files are ``flow.pvd`` and ``flow_0000.vtu``, ... in
            it), or a stem ``out/run`` or ``out/run.pvd`` (``out/run.pvd`` and
            ``out/run_0000.vtu``, ...; the directory is created if needed).

        Returns
        -------
        Path
            The ``.pvd`` file: one ``<DataSet timestep="t" file="..."/>`` per saved time (t
            in s), the VTU files named relative to its directory, so the series moves as a
            whole. Each VTU file holds the fields of the snapshot at its time as
            :meth:`Solution.save <granular_fluidity.results.solution.Solution.save>` writes
            them (``omega``, the normalized velocity, ``g``, ``s``, ``mu``, ``I``, ``P``,
            ``gamma_dot`` and the velocity in m/s, ``v_theta`` in an axisymmetric cell, ``v``
            in a planar one).
        """
        return transient_files.save_vtu_series(self, target)

    def save_npz(self, path: str | Path) -> Path:
        """Write the saved times and states and the observables to a compressed numpy
        archive at ``path`` (``np.load`` reads it back) and return ``path``.

        The arrays: ``t`` (s), ``u`` (the normalized velocity) and ``s`` (ln g), shape
        ``(len(t), N)``, ``g`` (1/s), ``nodes`` (the nodes' coordinates, m, shape ``(N,
        dim)``: r and z, x and z, or the column's heights), ``dirichlet`` (the wall nodes),
        the series of :meth:`observables` under their keys (with units, ``t_s`` aside) and,
        in a cell with a free surface, ``surface_r_m`` and ``surface_omega`` (shape
        ``(len(t), len(surface_r_m))``)."""
        return transient_files.save_npz(self, path)

    def summary(self) -> str:
        """A short report: the outcome, the work, the end time, the final torque or force on
        the moving boundaries (with inertia) and omega_p in a cell without inner wall."""
        status = "" if self.success else "NOT SUCCESSFUL: "
        lines = [
            f"flow in time, {self.disc.N} nodes, to t = {self.t[-1]:.6g} s: {status}{self.message}",
            f"{self.nit} steps ({self.rejected_steps} rejected), {self.newton_iterations} "
            f"Newton iterations, {self.factorizations} factorizations, {self.wall_time:.2f} s",
        ]
        sc = self.scales
        what = "torque" if sc.axisymmetric else "force"
        lines.append(
            f"{what} on the moving boundaries at t = {self.t[-1]:.6g} s: "
            f"{self.torque('rotating')[-1]:.5g} {sc.force_unit}"
        )
        if self.cell is not None and self.cell.Ri == 0.0:
            lines.append(f"omega_p at t = {self.t[-1]:.6g} s: {self.omega_p[-1]:.4f}")
        if self.steady is not None:
            lines.append("steady solution: " + self.steady.message)
        return "\n".join(lines)

    def __repr__(self) -> str:
        t = self.t[-1]
        return f"<TransientSolution N={self.disc.N} t_end={t:.4g} s success={self.success}>"
