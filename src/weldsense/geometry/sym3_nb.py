"""Scalar (numba) algebra of symmetric 3x3 matrices, given by their six entries
(xx, xy, xz, yy, yz, zz): no arrays, for the compiled filters' inner loops."""

from __future__ import annotations

from numba import njit


@njit(cache=True, inline="always")
def inv_sym3_s(axx, axy, axz, ayy, ayz, azz):
    """A⁻¹ by cofactors, A⁻¹ = adj(A) / det(A) (six entries; A must be invertible)."""
    cxx = ayy * azz - ayz * ayz
    cxy = axz * ayz - axy * azz
    cxz = axy * ayz - axz * ayy
    cyy = axx * azz - axz * axz
    cyz = axy * axz - axx * ayz
    czz = axx * ayy - axy * axy
    r = 1.0 / (axx * cxx + axy * cxy + axz * cxz)  # 1 / det(A): one division, six products
    return cxx * r, cxy * r, cxz * r, cyy * r, cyz * r, czz * r


@njit(cache=True, inline="always")
def mul_sym3_s(axx, axy, axz, ayy, ayz, azz, x0, x1, x2):
    """A x."""
    return axx * x0 + axy * x1 + axz * x2, axy * x0 + ayy * x1 + ayz * x2, axz * x0 + ayz * x1 + azz * x2
