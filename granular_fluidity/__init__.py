"""granular-fluidity: the nonlocal granular fluidity model of Henann & Kamrin (PNAS 2013).

Quick start::

    from granular_fluidity import solve_split_bottom
    sol = solve_split_bottom(H=20e-3, d=1.2e-3)     # SI units: m
    print(sol.summary())
"""

from ._validate import InputError
from .api import ShallowLayerWarning, solve_cell, solve_split_bottom
from .calibration import (
    CalibrationResult,
    ErfObservation,
    IdentifiabilityWarning,
    SurfaceFlow,
    TorqueObservation,
    calibrate,
    load_surface_flows,
)
from .discretize import Guards
from .flows import (
    deep_split_bottom_sweep,
    paper_deep_sweeps,
    solve_annular_shear,
    solve_linear_shear,
    torque_vs_H,
)
from .geometry import AnnularCell, split_bottom_cell
from .materials import GLASS_BEADS, GRAVITY, Material
from .mesh_cell import MeshCell, solve_mesh_cell

# the function sensitivity is not imported here: it would shadow its module
# granular_fluidity.sensitivity (use Solution.sensitivity or import it from the module)
from .sensitivity import SensitivityResult
from .solution import ErfFit, Solution
from .solver import NonConvergenceWarning, SolverError, SolverOptions

__version__ = "0.1.0"

__all__ = [
    "solve_split_bottom",
    "solve_cell",
    "solve_annular_shear",
    "solve_linear_shear",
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
]
