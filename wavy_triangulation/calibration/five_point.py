"""Essential-matrix-like matrices in a 4-D linear space: the five-point polynomial system.

Agrawal et al. 2012 §3.1 (8-point algorithm): the coplanarity matrix
``E = [A]_x R`` has exactly the structure of an essential matrix, so once the
linear constraints leave a 4-D space ``E = x E1 + y E2 + z E3 + E4`` (eq. 8,
``lambda_4 = 1``), the members that are essential-like are the solutions of
the polynomial system of Nister's five-point solver (Nister 2004, PAMI 26(6);
the Groebner-basis / action-matrix form of Stewenius et al. 2006):

    det(E) = 0                                  (1 cubic)
    2 E E^T E - tr(E E^T) E = 0                 (9 cubics, the Demazure/trace constraint)

in the three unknowns ``(x, y, z)``. The ten cubics are linear in the 20
monomials of degree <= 3. Gauss-Jordan elimination of the ten cubic monomials
leaves each of them as a combination of the ten basis monomials
``b = [x^2, xy, xz, y^2, yz, z^2, x, y, z, 1]`` of the quotient ring, which has
dimension 10 (generically 10 complex solutions). Multiplication by ``x`` maps
``b`` to monomials that are either in ``b`` or eliminated, which gives the
10x10 action matrix ``M_x`` with ``M_x b = x b``: its eigenvectors are ``b``
evaluated at the solutions. Written from the equations above with numpy only.
"""
from __future__ import annotations

import itertools

import numpy as np

# Monomial order: the ten cubics first (the first six are x * (x^2, xy, xz, y^2, yz, z^2)),
# then the quotient-ring basis b.
_MONOMIALS: tuple[tuple[int, int, int], ...] = (
    (3, 0, 0), (2, 1, 0), (2, 0, 1), (1, 2, 0), (1, 1, 1), (1, 0, 2),
    (0, 3, 0), (0, 2, 1), (0, 1, 2), (0, 0, 3),
    (2, 0, 0), (1, 1, 0), (1, 0, 1), (0, 2, 0), (0, 1, 1), (0, 0, 2),
    (1, 0, 0), (0, 1, 0), (0, 0, 1), (0, 0, 0),
)
_INDEX = {m: i for i, m in enumerate(_MONOMIALS)}
_QUADRATIC = tuple(m for m in _MONOMIALS if sum(m) <= 2)  # the 10 monomials of degree <= 2
_QUAD_INDEX = {m: i for i, m in enumerate(_QUADRATIC)}
# Linear factors are coefficient 4-vectors over (x, y, z, 1): variable k raises exponent k.
_UNIT = ((1, 0, 0), (0, 1, 0), (0, 0, 1), (0, 0, 0))


def _add(a: tuple[int, int, int], b: tuple[int, int, int]) -> tuple[int, int, int]:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _product_map(left: tuple, right: tuple, out_index: dict) -> np.ndarray:
    """0/1 matrix mapping the outer product of two coefficient vectors to the product's coefficients."""
    out = np.zeros((len(left) * len(right), len(out_index)))
    for (i, a), (j, b) in itertools.product(enumerate(left), enumerate(right)):
        out[i * len(right) + j, out_index[_add(a, b)]] = 1.0
    return out


_LIN_LIN = _product_map(_UNIT, _UNIT, _QUAD_INDEX)            # (16, 10)
_QUAD_LIN = _product_map(_QUADRATIC, _UNIT, _INDEX)  # (40, 20)
_LEVI = np.zeros((3, 3, 3))
for _p in itertools.permutations(range(3)):
    _LEVI[_p] = np.linalg.det(np.eye(3)[list(_p)])


def essential_constraints(basis: np.ndarray) -> np.ndarray:
    """(10, 20) coefficients of the ten cubic constraints on ``E = x E1 + y E2 + z E3 + E4``.

    Args:
        basis: (4, 3, 3) the matrices ``E1 .. E4``.

    Returns:
        Rows: the nine entries of ``2 E E^T E - tr(E E^T) E`` then ``det(E)``;
        columns: the monomials in ``_MONOMIALS`` order.
    """
    lin = np.moveaxis(np.asarray(basis, dtype=np.float64), 0, -1)  # (3, 3, 4): E_ij as a linear poly
    eet = np.einsum('ika,jkb->ijab', lin, lin).reshape(3, 3, 16) @ _LIN_LIN  # (3, 3, 10)
    eete = np.einsum('ika,kjb->ijab', eet, lin).reshape(3, 3, 40) @ _QUAD_LIN  # (3, 3, 20)
    trace = eet[0, 0] + eet[1, 1] + eet[2, 2]  # (10,)
    tre = np.einsum('a,ijb->ijab', trace, lin).reshape(3, 3, 40) @ _QUAD_LIN
    demazure = (2.0 * eete - tre).reshape(9, 20)
    # det(E) = eps_ijk E_0i E_1j E_2k: a (quadratic) x (linear) product
    cross = np.einsum('ijk,ia,jb->kab', _LEVI, lin[0], lin[1]).reshape(3, 16) @ _LIN_LIN  # (3, 10)
    det = np.einsum('ka,kb->ab', cross, lin[2]).reshape(40) @ _QUAD_LIN
    return np.vstack([demazure, det[None, :]])


def _action_matrix(coefficients: np.ndarray) -> np.ndarray | None:
    """10x10 matrix of multiplication by ``x`` on the basis ``b`` (None when elimination fails)."""
    lead, rest = coefficients[:, :10], coefficients[:, 10:]
    scale = np.abs(coefficients).max()
    if not np.isfinite(scale) or scale == 0.0:
        return None
    try:
        reduced = np.linalg.solve(lead / scale, rest / scale)  # cubic monomials = -reduced @ b
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(reduced)):
        return None
    action = np.zeros((10, 10))
    action[:6] = -reduced[:6]  # x * (x^2, xy, xz, y^2, yz, z^2) are the first six cubics
    action[6, 0] = 1.0         # x * x = x^2
    action[7, 1] = 1.0         # x * y = xy
    action[8, 2] = 1.0         # x * z = xz
    action[9, 6] = 1.0         # x * 1 = x
    return action


def essential_in_span(basis: np.ndarray, *, imag_tol: float = 1e-8) -> list[np.ndarray]:
    """Real essential-like matrices in the span of ``basis`` (Agrawal eq. 8 + Nister's system).

    Args:
        basis: (4, 3, 3) ``E1 .. E4``; the solutions are ``x E1 + y E2 + z E3 + E4``.
        imag_tol: eigenvalues with a relative imaginary part above this are complex roots (dropped).

    Returns:
        Up to ten coefficient vectors ``(x, y, z, 1)`` (4,), one per real solution
        (the caller combines them with whatever it stacked beside ``E``, e.g. ``s``).
    """
    basis = np.asarray(basis, dtype=np.float64)
    action = _action_matrix(essential_constraints(basis))
    if action is None:
        return []
    values, vectors = np.linalg.eig(action)
    out = []
    for k in range(10):
        if abs(values[k].imag) > imag_tol * max(1.0, abs(values[k].real)):
            continue
        b = vectors[:, k].real
        if abs(b[9]) < 1e-12 * np.abs(b).max():
            continue  # a root at infinity of the dehomogenised system
        out.append(np.array([b[6] / b[9], b[7] / b[9], b[8] / b[9], 1.0]))
    return out
