"""Shared driver of :func:`granular_fluidity.numerics.newton.nmt_newton` on toy problems (no mesh):
a dense direct solver and the run with tight tolerances and the residual test off."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from granular_fluidity.numerics.linear import make_solver
from granular_fluidity.numerics.newton import nmt_newton


def direct(J):
    """The package's direct (LU) solver of a dense or sparse matrix."""
    return make_solver("direct", sp.csr_matrix(J), None, amg_threshold=0)


def run(evaluate, jacobian, x0, **options):
    """``nmt_newton`` to a step of 1e-12 with no residual test, 60 iterations, no step cap
    and the direct solver; ``options`` override any of them or add others."""
    kw = dict(
        step_tol=1e-12,
        rtol=np.inf,
        max_iter=60,
        lambda_min=1e-8,
        check_residual=lambda x, R, a: (0.0,),
        verbose=False,
        label="toy",
        max_step=1e9,
        prepare=direct,
        eta_max=1e-2,
    )
    kw.update(options)
    return nmt_newton(evaluate, jacobian, np.asarray(x0, dtype=float), **kw)
