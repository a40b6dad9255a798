"""Small dense linear solves, written out over their (static) size.

A walker's equations of motion solve a few systems of a few unknowns at every
evaluation of the vector field: the mass matrix ``M`` (``n <= 6``), the contact
rows' ``A M^-1 A^T`` (``c <= 3``), a control law's square block of ``B``. On a
CPU, ``jnp.linalg.solve`` lowers to LAPACK calls (``getrf``, ``trsm``) that a
``vmap`` makes once per lane, and for matrices this small each call costs more
than its arithmetic: 1000 batched 2x2 solves took 304-491 us that way, 8-12 us
written out and 1.9-2.6 us as a Cholesky solve (``experiments/benchmarks/profile.py``,
2026-12-19). Written out, a solve is a few dozen elementwise operations that XLA
fuses and vectorises across the lanes, and that ``jvp``/``jacfwd`` differentiate
like any other.

Use them for systems of up to about 8 unknowns; the program grows as ``n^3``.
The plastic impact (``hybrid.impact``, once per domain rather than at every stage)
keeps ``jnp.linalg.solve``.
Shapes: ``K, A: (n, n)``; ``b: (n,)`` or ``(n, k)``; the result is shaped as ``b``.
"""

import jax.numpy as jnp
from jaxtyping import Array


def spd_solve(K: Array, b: Array) -> Array:
    """``K^-1 b`` for a symmetric positive definite ``K`` (a mass matrix, ``A M^-1 A^T``
    of independent contact rows) by its Cholesky factorisation ``K = L L^T``.

    **Arguments:** ``K`` ``(n, n)``, only its lower triangle read; ``b`` ``(n,)`` or
    ``(n, k)``.

    **Returns:** ``x`` shaped as ``b``. Not positive definite: NaN (``sqrt`` of a
    negative pivot), never a silently wrong number."""
    n = K.shape[0]
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        L[j][j] = jnp.sqrt(K[j, j] - sum(L[j][k] ** 2 for k in range(j)))
        for i in range(j + 1, n):
            L[i][j] = (K[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    y = []
    for i in range(n):
        y.append((b[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i])
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
    return jnp.stack(x)


def solve(A: Array, b: Array) -> Array:
    """``A^-1 b`` for a square ``A`` by Gaussian elimination with partial pivoting
    (the row of the largest remaining ``|A[i, k]|`` at each column, chosen with
    ``argmax`` and ``where``: no branches, so it vectorises across lanes).

    **Arguments:** ``A`` ``(n, n)``; ``b`` ``(n,)`` or ``(n, k)``.

    **Returns:** ``x`` shaped as ``b``; ``A`` singular: inf or NaN."""
    n = A.shape[-1]
    vec = b.ndim == 1
    M = jnp.concatenate([A, b[:, None] if vec else b], axis=1)
    rows = jnp.arange(n)
    for k in range(n - 1):
        piv = jnp.argmax(jnp.where(rows >= k, jnp.abs(M[:, k]), -1.0))
        rk, rp = M[k], M[piv]
        M = jnp.where((rows == k)[:, None], rp[None], jnp.where((rows == piv)[:, None], rk[None], M))
        M = M - jnp.where(rows > k, M[:, k] / M[k, k], 0.0)[:, None] * M[k][None]
    x = [None] * n
    for k in reversed(range(n)):
        r = M[k, n:]
        for j in range(k + 1, n):
            r = r - M[k, j] * x[j]
        x[k] = r / M[k, k]
    x = jnp.stack(x)
    return x[:, 0] if vec else x
