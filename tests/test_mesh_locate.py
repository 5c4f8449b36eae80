"""mesh.locate / mesh.probe_matrix: the tolerant element search behind mesh.transfer (the
midpoints of a refined mesh on a slanted boundary fall outside the coarse mesh by round-off,
where skfem's own search refuses them)."""

import numpy as np
import pytest
import skfem

from granular_fluidity.fem.mesh import locate, probe_matrix, transfer


def _slanted(quad: bool):
    """A trapezoid with a slanted bottom edge, z = 0.3 x, distorted."""
    m = skfem.MeshQuad.init_tensor(np.linspace(0.0, 1.0, 5), np.linspace(0.0, 1.0, 4))
    p = m.p.copy()
    p[1] = p[1] * (1.0 - 0.3 * p[0]) + 0.3 * p[0] + 0.05 * np.sin(7 * p[0]) * p[1] * (1 - p[1])
    m = skfem.MeshQuad(p, m.t)
    return m if quad else m.to_meshtri(style="x")


@pytest.mark.parametrize("quad", [False, True])
def test_points_on_the_boundary_and_just_outside(quad):
    m = _slanted(quad)
    x = np.linspace(0.0, 1.0, 37)
    on = np.array([x, 0.3 * x])
    # pushed out of the mesh by a round-off amount: still found
    eps = np.array([[0.3], [-1.0]]) * 1e-13
    cells, X = locate(m, on + eps)
    assert cells.shape == (37,) and X.shape == (2, 37, 1)
    # a linear field is reproduced at those points (P1 / Q1 exact for it)
    el = skfem.ElementQuad1() if quad else skfem.ElementTriP1()
    b = skfem.Basis(m, el)
    f = lambda p: 2.0 + 3.0 * p[0] - 1.5 * p[1]
    vals = f(b.doflocs)
    np.testing.assert_allclose(probe_matrix(b, on + eps) @ vals, f(on + eps), atol=1e-11)
    np.testing.assert_allclose(transfer(m, vals, on), f(on), atol=1e-11)
    # inside points agree with skfem's own probes
    inside = np.array([[0.21, 0.5, 0.77], [0.4, 0.6, 0.5]])
    np.testing.assert_allclose(probe_matrix(b, inside) @ vals, b.probes(inside) @ vals, atol=1e-13)
    # really outside: refused, naming the point
    with pytest.raises(ValueError, match=r"outside the mesh: \(0.5, 0.1\) m"):
        locate(m, np.array([[0.5], [0.1]]))


def test_quadratic_transfer_to_a_refined_slanted_mesh():
    """P2 on the refined trapezoid from the coarse P2 field: exact (nested spaces)."""
    m = _slanted(False)
    coarse, fine = (
        skfem.Basis(m, skfem.ElementTriP2()),
        skfem.Basis(m.refined(), skfem.ElementTriP2()),
    )
    vals = np.random.default_rng(0).standard_normal(coarse.N)
    out = transfer(m, vals, fine.doflocs)
    np.testing.assert_allclose(fine.probes(coarse.doflocs) @ out, vals, atol=1e-10)
