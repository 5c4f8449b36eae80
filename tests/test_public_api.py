"""The names of the package namespace: every one is importable from ``granular_fluidity``, and
``granular_fluidity.__all__`` lists exactly these."""

import granular_fluidity
from granular_fluidity import (
    GLASS_BEADS,
    GRAVITY,
    AnnularCell,
    CalibrationResult,
    ErfFit,
    ErfObservation,
    Guards,
    HeapResult,
    IdentifiabilityWarning,
    InclineResult,
    InputError,
    Material,
    MeshCell,
    NonConvergenceWarning,
    SensitivityResult,
    ShallowLayerWarning,
    Solution,
    SolverError,
    SolverOptions,
    SurfaceFlow,
    TimeOptions,
    TorqueObservation,
    TransientSolution,
    __version__,
    calibrate,
    deep_split_bottom_sweep,
    h_stop,
    h_stop_chute,
    load_surface_flows,
    paper_deep_sweeps,
    solve_annular_shear,
    solve_cell,
    solve_chute,
    solve_heap,
    solve_incline,
    solve_linear_shear,
    solve_mesh_cell,
    solve_split_bottom,
    split_bottom_cell,
    sweep,
    torque_vs_H,
    transient_cell,
    transient_incline,
    transient_linear_shear,
    transient_mesh_cell,
    transient_split_bottom,
)

NAMES = {
    "solve_split_bottom": solve_split_bottom,
    "solve_cell": solve_cell,
    "solve_annular_shear": solve_annular_shear,
    "solve_linear_shear": solve_linear_shear,
    "solve_incline": solve_incline,
    "solve_chute": solve_chute,
    "solve_heap": solve_heap,
    "transient_incline": transient_incline,
    "h_stop": h_stop,
    "h_stop_chute": h_stop_chute,
    "InclineResult": InclineResult,
    "HeapResult": HeapResult,
    "deep_split_bottom_sweep": deep_split_bottom_sweep,
    "paper_deep_sweeps": paper_deep_sweeps,
    "torque_vs_H": torque_vs_H,
    "Solution": Solution,
    "ErfFit": ErfFit,
    "Material": Material,
    "GLASS_BEADS": GLASS_BEADS,
    "GRAVITY": GRAVITY,
    "AnnularCell": AnnularCell,
    "split_bottom_cell": split_bottom_cell,
    "Guards": Guards,
    "SolverOptions": SolverOptions,
    "SolverError": SolverError,
    "NonConvergenceWarning": NonConvergenceWarning,
    "ShallowLayerWarning": ShallowLayerWarning,
    "InputError": InputError,
    "MeshCell": MeshCell,
    "solve_mesh_cell": solve_mesh_cell,
    "__version__": __version__,
    "SensitivityResult": SensitivityResult,
    "calibrate": calibrate,
    "CalibrationResult": CalibrationResult,
    "SurfaceFlow": SurfaceFlow,
    "ErfObservation": ErfObservation,
    "TorqueObservation": TorqueObservation,
    "IdentifiabilityWarning": IdentifiabilityWarning,
    "load_surface_flows": load_surface_flows,
    "sweep": sweep,
    "transient_cell": transient_cell,
    "transient_split_bottom": transient_split_bottom,
    "transient_linear_shear": transient_linear_shear,
    "transient_mesh_cell": transient_mesh_cell,
    "TransientSolution": TransientSolution,
    "TimeOptions": TimeOptions,
}


def test_all_lists_exactly_the_public_names():
    assert sorted(granular_fluidity.__all__) == sorted(NAMES)
    assert len(granular_fluidity.__all__) == len(set(granular_fluidity.__all__))


def test_each_name_is_the_object_of_the_namespace():
    for name, obj in NAMES.items():
        assert getattr(granular_fluidity, name) is obj, name


def test_sweep_is_the_sweep_function():
    from granular_fluidity.workflows.sweep import sweep as sweep_function

    assert "sweep" in granular_fluidity.__all__
    assert sweep is sweep_function and callable(sweep)


def test_solver_options_hold_what_a_user_sets():
    """SolverOptions: the convergence test, the limits and levels, the linear solver, what a
    failure does, and the strategy (the path's settings, with their own defaults)."""
    import dataclasses

    from granular_fluidity.solve.strategy import Strategy

    names = [f.name for f in dataclasses.fields(SolverOptions)]
    assert names == [
        "step_tol",
        "rtol",
        "max_iter",
        "coarse_levels",
        "linear_solver",
        "raise_on_failure",
        "verbose",
        "strategy",
    ]
    assert SolverOptions().strategy == Strategy()
    opt = SolverOptions(max_iter=7).with_strategy(quasi_newton=False)
    assert opt.max_iter == 7 and opt.strategy == Strategy(quasi_newton=False)


def test_results_speak_scipy_optimize_s_vocabulary():
    # success / message / nit, as scipy.optimize.OptimizeResult (CalibrationResult is one)
    sol = solve_split_bottom(H=10e-3, d=2.2e-3, h=2.2e-3)
    assert sol.success is sol.converged is True
    assert sol.nit == sol.iterations > 0 and sol.message == sol.result.message
    assert sol.result.success is True and sol.result.nit == sol.result.iterations
