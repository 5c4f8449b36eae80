"""The result of a solve: fields, surface flow, erf fit, torque, omega_p, export."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .._records import to_jsonable, write_record
from ..cells.annular import AnnularCell, SplitBottomCell
from ..fem import forms
from ..fem.forms import Discretization
from ..model.rheology import inertial_number
from ..numerics.newton import SolverError
from ..solve.result import NewtonResult, OptimizeVocabulary
from .erf_fit import ErfFit, fit_erf

if TYPE_CHECKING:  # sensitivity is an analysis on top of Solution: no import at run time
    from .sensitivity import SensitivityResult

__all__ = ["ErfFit", "JsonRecord", "Solution", "fit_erf", "to_jsonable"]


def _vertex_projection(disc: Discretization) -> Callable[[np.ndarray], np.ndarray]:
    """For quadratic elements: the lumped, w_f-weighted L2 projection of quadrature-point
    values onto the linear element of the mesh's vertices (positive weights, so a weighted
    average: no over- or undershoot), interpolated linearly to the element's degrees of
    freedom (P2 vertex functions integrate to zero, so there is no lumped quadratic mass)."""
    import skfem

    b = disc.basis
    mesh = b.mesh
    lin = skfem.Basis(mesh, mesh.elem(), quadrature=(b.X, b.W))
    nv = mesh.p.shape[1]
    t = lin.element_dofs  # (nloc1, nelems): the vertices
    phi = [np.asarray(lin.basis[i][0]) for i in range(t.shape[0])]  # (nelems, nqp) each
    # the linear functions at the quadratic element's reference degrees of freedom
    at = skfem.Basis(
        mesh,
        mesh.elem(),
        quadrature=(np.asarray(b.elem.doflocs).T, np.ones(b.elem.doflocs.shape[0])),
    )
    phi_dof = [np.asarray(at.basis[i][0]) for i in range(t.shape[0])]  # (nelems, nloc2)
    dofs2 = b.element_dofs  # (nloc2, nelems)
    wdx = disc.w_f * b.dx
    mass = np.zeros(nv)
    for i in range(t.shape[0]):
        np.add.at(mass, t[i], np.sum(wdx * phi[i], axis=1))

    def proj(val: np.ndarray) -> np.ndarray:
        load = np.zeros(nv)
        for i in range(t.shape[0]):
            np.add.at(load, t[i], np.sum(wdx * val * phi[i], axis=1))
        vert = load / mass
        out = np.empty(b.N)
        for k in range(dofs2.shape[0]):
            out[dofs2[k]] = sum(phi_dof[i][:, k] * vert[t[i]] for i in range(t.shape[0]))
        return out

    return proj


class JsonRecord:
    """:meth:`save_json` for a result whose record is its :meth:`to_dict` (a steady solution,
    a flow in time)."""

    def to_dict(self) -> dict:
        """The record of the result (each result class defines its own)."""
        raise NotImplementedError

    def save_json(self, path: str | Path) -> Path:
        """Write :meth:`to_dict` to ``path`` as strict JSON (non-finite values as null), with
        the provenance fields at its end
        (:func:`~granular_fluidity.workflows.record_file.write_record`)."""
        path = Path(path)
        write_record(path, self.to_dict())
        return path


class Solution(OptimizeVocabulary, JsonRecord):
    """Steady flow in an annular cell (``cell`` set), a mesh cell (``mesh_cell`` set, a
    :class:`~granular_fluidity.cells.mesh_cell.MeshCell`) or a planar column.

    The cell is the description of what was solved: a
    :class:`~granular_fluidity.cells.annular.SplitBottomCell` (as
    :func:`~granular_fluidity.flows.split_bottom.solve_split_bottom` builds) is a split-bottom
    cell, whose surface flow :meth:`fit_erf` fits by Eq. 5 and whose :meth:`to_dict` and
    :meth:`summary` report that fit.

    Nodal fields (numpy arrays over the mesh nodes ``r``, ``z``, SI units):
    ``omega`` (normalized revolution rate, or v/V in a column), ``v_theta`` (m/s), ``g``
    (fluidity, 1/s), ``mu`` (stress ratio), ``gamma_dot`` (1/s), ``I`` (inertial number) and
    ``P`` (Pa). ``mu``, ``gamma_dot`` and ``I`` are element quantities projected to nodes.

    Solver outcome, in the style of ``scipy.optimize.OptimizeResult``: ``converged`` (alias
    ``success``), ``message``, ``iterations``, ``history`` (one dict per Newton iteration),
    ``residual_history`` and ``wall_time`` (s).
    """

    def __init__(
        self,
        disc: Discretization,
        result: NewtonResult,
        *,
        cell: AnnularCell | None = None,
        params: dict | None = None,
        mesh_cell: Any = None,  # a MeshCell (not imported: mesh_cell.py imports this module)
    ) -> None:
        self.disc = disc
        self.cell = cell
        # a granular_fluidity.cells.mesh_cell.MeshCell (duck-typed here: that module imports this
        # one); its kind says how reactions become torques (axisymmetric) or forces (planar)
        self.mesh_cell = mesh_cell
        self.params = dict(params or {})
        self.result = result
        self.u = result.u
        self.s = result.s
        self.converged = bool(result.converged)
        self.message = result.message
        self.iterations = int(result.iterations)
        self.history = result.history
        self.wall_time = float(result.wall_time)
        self._reactions: np.ndarray | None = None
        self._fit: ErfFit | None = None
        X = disc.basis.doflocs
        self.mesh = disc.basis.mesh
        if X.shape[0] == 2:
            self.r, self.z = X[0].copy(), X[1].copy()
        else:
            self.r, self.z = None, X[0].copy()
        self._project()

    # ---------------------------------------------------------------- fields
    @property
    def residual_history(self) -> list[float]:
        """Largest block relative residual at each Newton iteration."""
        return [max(h["rel_residual"]) for h in self.history]

    @property
    def omega(self) -> np.ndarray:
        """Normalized revolution rate ``v_theta / (Omega r)`` (annular) or ``v / V`` (column)."""
        return self.u

    @property
    def g(self) -> np.ndarray:
        """Granular fluidity, 1/s."""
        return np.exp(self.s)

    @property
    def v_theta(self) -> np.ndarray:
        """Azimuthal velocity in m/s (annular cells only)."""
        if self.cell is not None:
            return self.cell.Omega * self.r * self.u
        if self.mesh_cell is not None and self.mesh_cell.kind == "axisymmetric":
            return self.mesh_cell.rate * self.r * self.u
        raise AttributeError(
            "v_theta is defined for axisymmetric cells; use omega * V in a planar cell or column"
        )

    def _project(self) -> None:
        disc = self.disc
        q = forms.quad_state(disc, self.u, self.s)
        asmb = disc.assembly  # weighted L2 projection with a lumped mass, int w_f val phi_i
        mass = asmb.value_load(disc.w_f)
        proj: Callable[[np.ndarray], np.ndarray]
        if np.all(mass > 0) and disc.basis.N == disc.basis.mesh.p.shape[1]:

            def proj(val: np.ndarray) -> np.ndarray:
                return asmb.value_load(disc.w_f * val) / mass
        else:
            proj = _vertex_projection(disc)
        self.mu = proj(q.mu)
        self.gamma_dot = proj(q.gamma_dot)
        self.P = np.asarray(disc.P_nodal, dtype=float).copy()
        self.I = inertial_number(self.gamma_dot, self.P, disc.material, disc.d)
        self._quad = q
        for name in ("u", "s", "mu", "gamma_dot", "P", "I"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise SolverError(
                    f"the solution has non-finite values in {name}",
                    self.result.history,
                    (self.u, self.s),
                )

    # ---------------------------------------------------------------- surface flow
    def surface_nodes(self) -> np.ndarray:
        """The indices of the nodes on the free surface ``z = H``, sorted by r; in a mesh
        cell, the degrees of freedom on its free-surface tags, sorted by x."""
        if self.mesh_cell is not None:
            mc = self.mesh_cell
            tags = mc.tags_of("free_surface")
            if not tags:
                raise ValueError("surface_profile: this mesh cell has no 'free_surface' tag")
            basis = self.disc.basis
            facets = np.concatenate([basis.mesh.boundaries[t] for t in tags])
            top = np.unique(basis.get_dofs(facets).all())
            return top[np.argsort(self.r[top], kind="stable")]
        cell = self._need_cell("surface_profile")
        top = np.flatnonzero(np.abs(self.z - cell.H) <= 1e-9 * cell.H)
        return top[np.argsort(self.r[top])]

    def surface_profile(self) -> tuple[np.ndarray, np.ndarray]:
        """``(r, omega)`` along the free surface ``z = H``, sorted by r (m, dimensionless); in a
        mesh cell, the degrees of freedom on its free-surface tags, sorted by x."""
        top = self.surface_nodes()
        return self.r[top], self.u[top]

    def fit_erf(self) -> ErfFit:
        """Least-squares fit of the surface flow to Eq. 5; see :class:`ErfFit` (computed once)."""
        if self._fit is None:
            self._fit = self._fit_erf()
        return self._fit

    def _fit_erf(self) -> ErfFit:
        return fit_erf(*self.surface_profile())

    @property
    def omega_p(self) -> float:
        """``omega(r = 0, z = H)``: rotation of the top centre point (cells with ``Ri = 0``)."""
        cell = self._need_cell("omega_p")
        if cell.Ri != 0.0:
            raise ValueError(
                f"omega_p needs a cell without inner wall (Ri = 0), this one has Ri={cell.Ri!r}"
            )
        _, om = self.surface_profile()
        return float(om[0])

    # ---------------------------------------------------------------- values at points
    #: The fields :meth:`value_at` interpolates (``g`` through ``s = ln g``).
    FIELDS = ("omega", "g", "s", "mu", "gamma_dot", "I", "P", "v_theta")

    def value_at(
        self, field: str, r: np.ndarray | float, z: np.ndarray | float
    ) -> np.ndarray | float:
        """The finite-element field ``field`` at the points ``(r, z)`` (m; x and z in a planar
        cell), from the element containing each point (the solve's own interpolant: linear or
        quadratic). ``field`` is one of :attr:`FIELDS`; ``g`` is ``exp`` of the interpolated
        ``s = ln g`` (positive everywhere). ``r`` and ``z`` broadcast; a scalar pair gives a
        float. A point outside the cell is a ValueError naming it."""
        from ..fem.mesh import probe_matrix

        if field not in self.FIELDS:
            raise ValueError(
                f"field must be one of {', '.join(map(repr, self.FIELDS))}, got {field!r}"
            )
        if self.r is None:
            raise ValueError("value_at needs a 2-D cell (r, z); a column has z only")
        r_b, z_b = np.broadcast_arrays(np.asarray(r, dtype=float), np.asarray(z, dtype=float))
        pts = np.vstack([r_b.ravel(), z_b.ravel()])
        M = probe_matrix(self.disc.basis, pts, what="value_at")
        if field == "g":
            out = np.exp(M @ self.s)
        elif field == "v_theta":
            out = self._rate_for_v_theta() * pts[0] * (M @ self.u)
        else:
            vals = {
                "omega": self.u,
                "s": self.s,
                "mu": self.mu,
                "gamma_dot": self.gamma_dot,
                "I": self.I,
                "P": self.P,
            }[field]
            out = M @ vals
        out = out.reshape(r_b.shape)
        return float(out) if out.ndim == 0 else out

    def _rate_for_v_theta(self) -> float:
        if self.cell is not None:
            return self.cell.Omega
        if self.mesh_cell is not None and self.mesh_cell.kind == "axisymmetric":
            return self.mesh_cell.rate
        raise ValueError(
            "v_theta is defined for axisymmetric cells; use omega * V in a planar cell"
        )

    # ---------------------------------------------------------------- torque
    def reactions(self) -> np.ndarray:
        """Nodal reactions of the momentum equation, ``int eta w_m grad u . grad phi_i``
        (N m per radian at the Dirichlet nodes of an annular cell; ~0 elsewhere)."""
        if self._reactions is None:  # assembled once: every torque is a sum of these
            self._reactions = forms.residual(self.disc, self.u, self.s, self._quad)[0]
        return self._reactions.copy()

    def boundary_torques(self) -> dict[str, float]:
        """Torque (N m) that each rough boundary (``"inner"``, ``"outer"``, ``"floor[k]"``, or
        the rough tags of a mesh cell) exerts on the material, from the nodal reactions
        (docs/model.md). A node shared by two boundaries (a corner, the split node) counts half
        in each. In a planar mesh cell: the force per unit length along the flow (N/m)."""
        if self.mesh_cell is None:
            self._need_cell("boundary_torques")
        planar = self.mesh_cell is not None and self.mesh_cell.kind == "planar"
        factor = 1.0 if planar else 2.0 * math.pi
        R = self.reactions()
        return {
            name: float(factor * np.sum(w * R[nodes]))
            for name, (nodes, w, _) in self.disc.boundaries.items()
        }

    def torque(self, which: str = "rotating") -> float:
        """Torque (N m) exerted on the material by the rough boundaries.

        ``which="rotating"``: the boundaries with a nonzero prescribed rate; ``"fixed"``: those
        at rest; ``"total"``: all of them, zero up to the solver tolerance (torque balance); or
        the name of one boundary (see :meth:`boundary_torques`)."""
        T = self.boundary_torques()
        rates = {name: val for name, (_, _, val) in self.disc.boundaries.items()}
        if which == "rotating":
            return float(sum(v for k, v in T.items() if rates[k] != 0.0))
        if which == "fixed":
            return float(sum(v for k, v in T.items() if rates[k] == 0.0))
        if which == "total":
            return float(sum(T.values()))
        if which in T:
            return T[which]
        raise ValueError(
            f"which must be 'rotating', 'fixed', 'total' or one of {sorted(T)}, got {which!r}"
        )

    @property
    def iterations_text(self) -> str:
        """The finest level's iterations in words: ``"6 Newton iterations"``, or with
        quasi-Newton steps ``"9 iterations (2 Newton, 7 quasi-Newton)"``."""
        qn = self.result.quasi_newton_steps
        if not qn:
            return f"{self.iterations} Newton iterations"
        return f"{self.iterations} iterations ({self.iterations - qn} Newton, {qn} quasi-Newton)"

    @property
    def status_text(self) -> str:
        """The outcome in words, the iteration count said once: the solver's message
        (``"converged in 9 iterations"``, with the stages if any) and the split into Newton
        and quasi-Newton steps if there are quasi-Newton steps, or ``"NOT CONVERGED
        (<message>), <iterations_text>"``."""
        qn = self.result.quasi_newton_steps
        if self.converged:  # the message says "converged in N iterations[: the stages]"
            split = f" ({self.iterations - qn} Newton, {qn} quasi-Newton)" if qn else ""
            return f"{self.message}{split}"
        return f"NOT CONVERGED ({self.message}), {self.iterations_text}"

    # ---------------------------------------------------------------- output
    def to_dict(self) -> dict:
        """Scalar results and inputs as a JSON-ready dict (SI units, stated per key).

        ``iterations``, ``krylov_iterations``, ``linear_fallbacks``, ``damped_steps``,
        ``quasi_newton_steps`` and ``residual_history`` are those of the finest level's Newton
        steps (continuation stages included); ``linear_counts`` counts every linear solve of
        the whole solve (Picard start and coarse levels too), and ``coarse_levels`` has each
        coarse level's. A split-bottom cell (``cell`` a
        :class:`~granular_fluidity.cells.annular.SplitBottomCell`) adds the erf fit
        (``R_c_m``, ``W_m``, ``erf_max_misfit``, and ``erf_fit_success`` and
        ``erf_fit_message``: whether the surface has a band, see :class:`ErfFit`) and the
        surface flow."""
        out = {
            "converged": self.converged,
            "message": self.message,
            "iterations": self.iterations,
            "wall_time_s": self.wall_time,
            "nodes": int(self.disc.N),
            "residual_history": self.residual_history,
            "linear_solvers": self.result.linear_solvers,
            "krylov_iterations": self.result.krylov_iterations,
            "linear_fallbacks": self.result.linear_fallbacks,
            "linear_counts": self.result.linear_counts.as_dict(),
            "damped_steps": self.result.damped_steps,
            "quasi_newton_steps": self.result.quasi_newton_steps,
            "continuation": [dict(st) for st in self.result.continuation],
            "coarse_levels": list(getattr(self.result, "levels", [])),
        }
        out.update({k: v for k, v in self.params.items()})
        if self.mesh_cell is not None:
            unit = "N_per_m" if self.mesh_cell.kind == "planar" else "Nm"
            out.update({f"boundary_{k}_{unit}": v for k, v in self.boundary_torques().items()})
        if self.cell is not None:
            out.update(
                {
                    "torque_rotating_Nm": self.torque("rotating"),
                    "torque_fixed_Nm": self.torque("fixed"),
                }
            )
        if self._is_split_bottom:
            out.update(self.erf_record())
        if self.cell is not None and self.cell.Ri == 0.0:
            out["omega_p"] = self.omega_p
        return out

    def erf_record(self) -> dict[str, Any]:
        """The erf fit of the surface flow (:meth:`fit_erf`) and the flow itself, as the
        JSON records hold them: ``R_c_m``, ``W_m`` (m), ``erf_max_misfit``,
        ``erf_fit_success``, ``erf_fit_message``, ``surface_r_m`` (m) and ``surface_omega``
        (the surface's omega, a fraction of the wall's rate)."""
        fit = self.fit_erf()
        r, om = self.surface_profile()
        return {
            "R_c_m": fit.R_c,
            "W_m": fit.W,
            "erf_max_misfit": fit.max_misfit,
            "erf_fit_success": fit.success,
            "erf_fit_message": fit.message,
            "surface_r_m": r.tolist(),
            "surface_omega": om.tolist(),
        }

    def save(self, path: str | Path) -> Path:
        """Write the nodal fields to a .vtu file (meshio), laid out in the r-z plane
        (x = r, y = z, in m): ``omega``, ``g`` (1/s), ``s = ln g`` (where g underflows in the
        rigid zones), ``mu``, ``I``, ``P`` (Pa), ``gamma_dot`` (1/s) and the velocity in m/s:
        ``v_theta`` in an axisymmetric cell, ``v`` (along the flow) in a planar one.

        A mesh cell's boundary tags are kept: its boundary facets follow the elements as
        ``line`` cells, with the integer cell data ``boundary`` (0 on the elements, ``k + 1``
        on the facets of the k-th tag, in the order of the cell's conditions) and, per tag,
        an indicator ``tag:<name>`` (1 on its facets, 0 elsewhere), so the names survive in
        the file (VTU keeps no field data)."""
        import meshio

        path = Path(path)
        m = self.mesh
        # the mesh's vertices (with quadratic elements their degrees of freedom come first:
        # the fields are written at the vertices only)
        nv = m.p.shape[1]
        if self.r is None:
            pts = np.column_stack([np.zeros(nv), self.z[:nv], np.zeros(nv)])
            cells = [("line", m.t.T.copy())]
        else:
            pts = np.column_stack([self.r[:nv], self.z[:nv], np.zeros(nv)])
            cells = [("triangle" if m.t.shape[0] == 3 else "quad", m.t.T.copy())]
        data = {
            "omega": self.u,
            "g": self.g,
            "s": self.s,
            "mu": self.mu,
            "I": self.I,
            "P": self.P,
            "gamma_dot": self.gamma_dot,
        }
        if self.cell is not None or (
            self.mesh_cell is not None and self.mesh_cell.kind == "axisymmetric"
        ):
            data["v_theta"] = self.v_theta
        else:  # a planar cell: the velocity along the flow, V u
            speed = self.mesh_cell.rate if self.mesh_cell is not None else np.max(self.disc.w_m)
            data["v"] = float(speed) * self.u
        data = {k: np.asarray(v)[:nv] for k, v in data.items()}
        cell_data = {}
        if self.mesh_cell is not None and m.boundaries:
            names = [n for n in self.mesh_cell.conditions if n in m.boundaries]
            facets = [np.asarray(m.boundaries[n], dtype=np.int64) for n in names]
            ids = np.concatenate([np.full(f.size, k + 1) for k, f in enumerate(facets)])
            lines = m.facets[:, np.concatenate(facets)].T.copy()
            cells.append(("line", lines))
            ne = m.t.shape[1]
            cell_data["boundary"] = [np.zeros(ne, dtype=np.int32), ids.astype(np.int32)]
            for k, n in enumerate(names):
                cell_data[f"tag:{n}"] = [
                    np.zeros(ne, dtype=np.int8),
                    (ids == k + 1).astype(np.int8),
                ]
        meshio.write(
            str(path), meshio.Mesh(pts, cells, point_data=data, cell_data=cell_data or None)
        )
        return path

    def summary(self) -> str:
        """A short human-readable report with units."""
        lines = []
        p = self.params
        if self.cell is not None:
            c = self.cell
            lines.append(
                f"annular cell Ri={c.Ri * 1e3:g} mm, Ro={c.Ro * 1e3:g} mm, H={c.H * 1e3:g} mm, "
                f"Omega={c.Omega:g} rad/s, d={self.disc.d * 1e3:g} mm, "
                f"form={self.disc.form}"
            )
        lines.append(f"mesh: {self.disc.N} nodes, h={p.get('h_m', float('nan')) * 1e3:.4g} mm")
        status = self.status_text
        solvers = self.result.linear_solvers
        fb = self.result.linear_fallbacks
        lin = (
            f" ({self.result.krylov_iterations} Krylov iterations, {'/'.join(solvers)}"
            + (f", {fb} fallbacks to LU" if fb else "")
            + ")"
            if solvers and solvers != ["direct"]
            else ""
        )
        lines.append(f"solver: {status}{lin}, {self.wall_time:.2f} s")
        if self._is_split_bottom:
            fit = self.fit_erf()
            lines.append(
                f"R_c = {fit.R_c * 1e3:.3f} mm   W = {fit.W * 1e3:.3f} mm   "
                f"erf misfit = {fit.max_misfit:.4f}"
                + ("" if fit.success else f"   (not a band: {fit.message})")
            )
        if self.cell is not None:
            lines.append(f"torque on rotating part = {self.torque('rotating'):.5g} N m")
            if self.cell.Ri == 0.0:
                lines.append(f"omega_p = {self.omega_p:.4f}")
        return "\n".join(lines)

    @property
    def _is_split_bottom(self) -> bool:
        # the erf fit (Eq. 5) describes split-bottom surface flows; elsewhere it means nothing
        return isinstance(self.cell, SplitBottomCell)

    def _need_cell(self, what: str) -> AnnularCell:
        if self.cell is None:
            raise AttributeError(f"{what} is defined for annular cells only")
        return self.cell

    def __repr__(self) -> str:
        return f"<Solution {self.disc.form} N={self.disc.N} converged={self.converged}>"

    def sensitivity(
        self,
        outputs: Sequence[str | tuple] | str,
        params: Sequence[str] = ("A",),
        *,
        method: str = "auto",
    ) -> SensitivityResult:
        """Derivatives of ``outputs`` (e.g. ``["R_c", "W"]``) with respect to the material
        parameters ``params`` (e.g. ``("A", "mu_s")``) by the adjoint method; see
        :func:`granular_fluidity.results.sensitivity.sensitivity`."""
        from .sensitivity import sensitivity

        return sensitivity(self, outputs, params, method=method)
