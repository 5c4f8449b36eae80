"""granular-fluidity: the nonlocal granular fluidity model of Henann & Kamrin (PNAS 2013).

Quick start::

    from granular_fluidity import solve_split_bottom
    sol = solve_split_bottom(H=20e-3, d=1.2e-3)     # SI units: m
    print(sol.summary())
"""

from ._validate import InputError
from ._version import __version__
from .calibration.calibrate import (
    CalibrationResult,
    ErfObservation,
    IdentifiabilityWarning,
    SurfaceFlow,
    TorqueObservation,
    calibrate,
    load_surface_flows,
)
from .cells.annular import AnnularCell, split_bottom_cell
from .cells.mesh_cell import MeshCell
from .flows.annular_shear import solve_annular_shear
from .flows.chute import solve_chute
from .flows.heap import HeapResult, solve_heap
from .flows.height_sweeps import deep_split_bottom_sweep, paper_deep_sweeps, torque_vs_H
from .flows.incline import InclineResult, h_stop, solve_incline
from .flows.incline_section import h_stop_chute
from .flows.incline_transient import transient_incline
from .flows.linear_shear import solve_linear_shear
from .flows.mesh_cells import solve_mesh_cell
from .flows.split_bottom import ShallowLayerWarning, solve_cell, solve_split_bottom
from .flows.transient import (
    transient_cell,
    transient_linear_shear,
    transient_mesh_cell,
    transient_split_bottom,
)
from .model.guards import Guards
from .model.materials import GLASS_BEADS, GRAVITY, Material
from .numerics.newton import SolverError

# the function sensitivity is not exported here: use Solution.sensitivity, or import it from
# granular_fluidity.results.sensitivity
from .results.sensitivity import SensitivityResult
from .results.solution import ErfFit, Solution
from .results.transient import TransientSolution
from .solve.options import NonConvergenceWarning, SolverOptions
from .solve.transient import TimeOptions
from .workflows.sweep import sweep

__all__ = [
    "solve_split_bottom",
    "solve_cell",
    "solve_annular_shear",
    "solve_linear_shear",
    "solve_incline",
    "h_stop",
    "h_stop_chute",
    "InclineResult",
    "solve_chute",
    "solve_heap",
    "HeapResult",
    "transient_incline",
    "deep_split_bottom_sweep",
    "paper_deep_sweeps",
    "torque_vs_H",
    "Solution",
    "ErfFit",
    "Material",
    "GLASS_BEADS",
    "GRAVITY",
    "AnnularCell",
    "split_bottom_cell",
    "Guards",
    "SolverOptions",
    "SolverError",
    "NonConvergenceWarning",
    "ShallowLayerWarning",
    "InputError",
    "MeshCell",
    "solve_mesh_cell",
    "__version__",
    "SensitivityResult",
    "calibrate",
    "CalibrationResult",
    "SurfaceFlow",
    "ErfObservation",
    "TorqueObservation",
    "IdentifiabilityWarning",
    "load_surface_flows",
    "sweep",
    "transient_cell",
    "transient_split_bottom",
    "transient_linear_shear",
    "transient_mesh_cell",
    "TransientSolution",
    "TimeOptions",
]
