"""Linear multistep solvers written to diffrax's solver API.

diffrax ships Runge--Kutta methods, whose every step costs ``stages`` evaluations
of the vector field (six for :class:`diffrax.Tsit5`, first-same-as-last). A linear
multistep method reuses the vector field's values at the previous steps instead:
:class:`Adams` costs two evaluations per step at any order. Its history lives in
``solver_state`` as fixed-shape arrays with a count of valid entries (the pattern
of :class:`diffrax.LeapfrogMidpoint`), so that it works under ``jax.vmap`` with lanes
whose histories differ, and diffrax keeps it unchanged across a rejected step.

Nothing here depends on the rest of jaxwalk: the module could go upstream as is.
"""

from collections.abc import Callable
from typing import ClassVar

import diffrax as dfx
import equinox as eqx
import jax
import jax.lax as lax
import jax.numpy as jnp
import jax.tree_util as jtu
from jaxtyping import Array, ArrayLike, PyTree

__all__ = ["Adams", "AdamsInterpolation", "integration_weights"]


def integration_weights(nodes: Array, count: ArrayLike, sigma: ArrayLike) -> Array:
    r"""Quadrature weights of the polynomial interpolating at the first ``count`` nodes.

    Finds ``w`` with $\int_0^\sigma p(s)\,ds = \sum_j w_j\,p(\tau_j)$ for every
    polynomial $p$ of degree below ``count``: $w_j$ is the integral of the $j$-th
    Lagrange basis polynomial of the valid nodes, built factor by factor in the
    monomial basis (elementwise operations only: no linear solve, which on a CPU is a
    library call per step, and one per lane under ``vmap``). The nodes past ``count``
    get weight zero (their values may be anything finite), so that the number of
    valid nodes may be traced and differ between the lanes of a ``vmap``.

    **Arguments:**

    - `nodes`: shape `(N,)`, the interpolation nodes $\tau_j$ in units of the step
        (the step being $[0, 1]$); the first `count` must be distinct.
    - `count`: integer scalar in `[1, N]`, the number of valid nodes.
    - `sigma`: scalar, the upper limit of the integral.

    **Returns:**

    The weights, shape `(N,)`, zero past `count`.
    """
    n = nodes.shape[0]
    j = jnp.arange(n)
    valid = j < count
    nodes = jnp.where(valid, nodes, 0.0)
    # coef[j, i]: the coefficient of s^i in prod_{m != j, m valid} (s - nodes[m])
    coef = jnp.zeros((n, n), nodes.dtype).at[:, 0].set(1.0)
    denom = jnp.ones((n,), nodes.dtype)
    for m in range(n):
        use = valid[m] & (j != m)
        times_s = jnp.concatenate([jnp.zeros((n, 1), nodes.dtype), coef[:, :-1]], axis=1)
        coef = jnp.where(use[:, None], times_s - nodes[m] * coef, coef)
        denom = jnp.where(use, denom * (nodes - nodes[m]), denom)
    powers = jnp.asarray(sigma, nodes.dtype) ** (j + 1) / (j + 1)  # int_0^sigma s^i ds
    denom = jnp.where(valid, denom, 1.0)  # (a node past count may coincide with a valid one)
    return jnp.where(valid, (coef @ powers) / denom, 0.0)


# |C*_k / C_k|: the ratio of the error constants of the k-value Adams-Moulton and
# Adams-Bashforth formulas (both of order k; Hairer, Norsett and Wanner, III.1), k = 1..6
_ERROR_RATIO = (1.0, 1 / 5, 1 / 9, 19 / 251, 27 / 475, 863 / 19087)


def _combine(weights: Array, ks: PyTree[Array]) -> PyTree[Array]:
    """``sum_j weights[j] * ks[j]`` over the leading axis of every leaf."""
    return jtu.tree_map(
        lambda k: jnp.tensordot(weights.astype(k.dtype), k, axes=1, precision=lax.Precision.HIGHEST),
        ks,
    )


def _safe_step(t0, t1):
    """``t1 - t0``, but one where it is zero (a lane of a batch that is done runs
    its steps over an empty interval; its results are discarded)."""
    h = t1 - t0
    return jnp.where(h == 0, jnp.ones_like(h), h)


class AdamsInterpolation(dfx.AbstractLocalInterpolation):
    r"""Dense output of an :class:`Adams` step: the corrector's own polynomial,

    $y(t) = y_0 + \int_{t_0}^{t} P(s)\,ds$, with $P$ interpolating the vector field at
    the corrector's nodes (the step's end, then the history), so that it is exactly
    the step's solution at `t1` and of the method's order inside the step.

    **Arguments:**

    - `t0`, `t1`: the step.
    - `y0`: the solution at `t0`.
    - `nodes`: shape `(N,)`, the corrector's nodes in units of the step, `(t_j - t0) / (t1 - t0)`.
    - `ks`: PyTree of shape `(N, *y.shape)`: the vector field at each node times the
        step's control (for an ODE, `(t1 - t0) * f_j`).
    - `count`: integer scalar, the number of valid nodes.
    """

    t0: ArrayLike
    t1: ArrayLike
    y0: PyTree[Array]
    nodes: Array
    ks: PyTree[Array]
    count: Array

    def evaluate(self, t0: ArrayLike, t1: ArrayLike | None = None, left: bool = True) -> PyTree[Array]:
        del left
        if t1 is not None:
            return jtu.tree_map(lambda a, b: a - b, self.evaluate(t1), self.evaluate(t0))
        sigma = (t0 - self.t0) / _safe_step(self.t0, self.t1)
        w = integration_weights(self.nodes, self.count, sigma)
        return jtu.tree_map(lambda y, d: y + d, self.y0, _combine(w, self.ks))


class Adams(dfx.AbstractAdaptiveSolver):
    r"""Variable-step Adams--Bashforth--Moulton method in PECE form.

    Each step predicts with the Adams--Bashforth formula on the last $k$ values of
    the vector field (order $k$), evaluates there, corrects with the Adams--Moulton
    formula on those $k$ values and the new one (order $k + 1$: local extrapolation),
    and evaluates at the corrected value; that last evaluation starts the next step
    (first-same-as-last), so a step costs **two** evaluations of the vector field.
    The coefficients, for any spacing of the history, are the integrals of the
    polynomial interpolating the history (:func:`integration_weights`). The error
    estimate is the difference of corrector and predictor: the local error of the
    order-$k$ predictor (the order-$(k+1)$ corrector being far more accurate). Like
    the embedded pair of [`diffrax.Dopri5`][] it estimates the lower order's error and
    advances with the higher (local extrapolation). With `scaled_error` it is that
    difference times the ratio of the error constants of the $k$-value
    Adams--Moulton and Adams--Bashforth formulas ($1/5$, $1/9$, $19/251$, $27/475$,
    $863/19087$ for $k = 2..6$): the order-$k$ corrector's error, as Shampine and
    Gordon's codes estimate it; 18x smaller at order 6, so the same `rtol` gives
    larger steps and larger errors. (On jaxwalk's biped, whose steps start right
    after impacts with a foot at the ground, the unscaled estimate's more accurate
    first steps are what keep a scuff from firing: the default.)

    The order ramps up from 2 (Euler predicting, the trapezoidal rule correcting)
    by one per accepted step: at the start of every `diffeqsolve`, and after every
    jump (`made_jump`). With `variable_order` each step also forms the
    estimates the neighbouring orders would have given over it (from the same two
    evaluations) and the next step takes the lower order if its estimate is no
    larger, the higher if its estimate is smaller: where the step size is limited by
    stability rather than accuracy (a stiff transient), a lower order's larger
    stability region pays (on a stiff linear test, 1.8x fewer steps at order 6; not
    on jaxwalk's biped, whose stiff phases it does not shorten, so it is off by
    default). Without it the order stays at `order` once reached. A
    rejected step leaves the history as it was (diffrax keeps the previous
    `solver_state`).

    `solver_state` is `(ts, fs, count, k)`: `ts` shape `(K,)` the times of the history
    (newest first, `ts[0]` the current time), `fs` a PyTree of shape `(K, *y.shape)`
    the vector field there, `count` the number of valid entries and `k <= count` the
    number the next step uses (its order is `k + 1`); `K = order - 1`.

    Dense output (for `SaveAt(ts=...)`, `SaveAt(dense=True)` and events' root finds)
    is the corrector's polynomial (:class:`AdamsInterpolation`), of the step's order.

    !!! warning

        Forward mode ([`diffrax.ForwardMode`][], `jax.jacfwd`) differentiates it
        exactly. Reverse mode through an adaptive solve
        ([`diffrax.RecursiveCheckpointAdjoint`][], [`diffrax.DirectAdjoint`][]) is
        wrong (up to ~1e-2 relative) when the solve's start time is itself
        differentiated and the history holds more than one value (order >= 3): the
        recomputation from checkpoints (also plain `jax.checkpoint` around the step
        and an adaptive accept/reject) gives another cotangent; with every step
        checkpointed (`RecursiveCheckpointAdjoint(checkpoints=max_steps)`) it is
        exact. Not understood yet.

    Meant for non-stiff problems whose vector field is expensive; a stiff one wants an
    implicit method (e.g. [`diffrax.Kvaerno5`][]). Where stability limits the steps
    as well as accuracy, an integral controller of reduced gain
    (`diffrax.PIDController(icoeff=0.5)`) rejects fewer steps than the full gain
    (on jaxwalk's biped, 6 % fewer steps in all at a smaller error).

    ??? cite "Reference"

        ```bibtex
        @book{hairer1993solving,
            title={Solving Ordinary Differential Equations I: Nonstiff Problems},
            author={Hairer, E. and N{\o}rsett, S. P. and Wanner, G.},
            edition={2},
            year={1993},
            publisher={Springer},
            note={Section III.5, variable step size multistep methods},
        }
        ```
    """

    term_structure: ClassVar = dfx.AbstractTerm
    interpolation_cls: ClassVar[Callable[..., AdamsInterpolation]] = AdamsInterpolation

    max_order: int = eqx.field(static=True)
    variable_order: bool = eqx.field(static=True)
    scaled_error: bool = eqx.field(static=True)

    def __init__(self, order: int = 6, variable_order: bool = False, scaled_error: bool = False):
        if not isinstance(order, int) or not 2 <= order <= 7:
            raise ValueError(f"Adams: order must be an integer in [2, 7], got {order!r}")
        self.max_order = order
        self.variable_order = bool(variable_order)
        self.scaled_error = bool(scaled_error)

    def order(self, terms):
        return self.max_order

    @property
    def history(self) -> int:
        """The number of past vector-field values kept, `order - 1`."""
        return self.max_order - 1

    def init(self, terms, t0, t1, y0, args):
        del t1
        f0 = terms.vf(t0, y0, args)
        return self._start(t0, f0)

    def _start(self, t0, f0):
        k = self.history
        ts = jnp.full((k,), t0, dtype=jnp.result_type(t0, float))
        fs = jtu.tree_map(lambda f: jnp.broadcast_to(f, (k,) + jnp.shape(f)), f0)
        one = jnp.asarray(1, dtype=jnp.int32)
        return ts, fs, one, one

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        ts, fs, count, k = solver_state
        if made_jump is not False:
            ts, fs, count, k = lax.cond(
                made_jump,
                lambda: self._start(t0, terms.vf(t0, y0, args)),
                lambda: (jnp.asarray(ts), fs, jnp.asarray(count, jnp.int32), jnp.asarray(k, jnp.int32)),
            )
        h = _safe_step(t0, t1)
        control = terms.contr(t0, t1)
        scale = jax.vmap(lambda f: terms.prod(f, control))
        tau = (ts - t0) / h  # (K,) nodes of the history in units of the step; tau[0] = 0
        nodes = jnp.concatenate([jnp.ones((1,), tau.dtype), tau])  # (K + 1,) the corrector's
        # the orders k - 1, k, k + 1 (as far as the history goes): their weights, (3, K) and (3, K + 1)
        # (the order k alone without variable_order)
        offsets = jnp.arange(-1, 2) if self.variable_order else jnp.zeros(1, int)
        orders = jnp.clip(k + offsets.astype(k.dtype), 1, count)
        weights = jax.vmap(integration_weights, in_axes=(None, 0, None))
        w_pred, w_corr = weights(tau, orders, 1.0), weights(nodes, orders + 1, 1.0)
        this = 1 if self.variable_order else 0

        # P: Adams-Bashforth on the last k values of the history
        ks = scale(fs)
        y_pred = jtu.tree_map(lambda y, d: y + d, y0, _combine(w_pred[this], ks))
        # E
        f_pred = terms.vf(t1, y_pred, args)
        # C: Adams-Moulton on the step's end and those k values
        ks_c = jtu.tree_map(lambda a, b: jnp.concatenate([a, b]), scale(jtu.tree_map(lambda f: f[None], f_pred)), ks)
        y1 = jtu.tree_map(lambda y, d: y + d, y0, _combine(w_corr[this], ks_c))
        # E: the next step's first value
        f1 = terms.vf(t1, y1, args)
        # the local error of the order-k predictor (or, scaled by the ratio of the
        # error constants, of the order-k corrector)
        ratio = jnp.asarray(_ERROR_RATIO[: self.history] if self.scaled_error else (1.0,) * self.history)
        y_error = jtu.tree_map(lambda a, b: ratio[k - 1].astype(a.dtype) * (a - b), y1, y_pred)

        count1 = jnp.minimum(count + 1, self.history)
        if self.variable_order:
            # the corrector-predictor differences the neighbouring orders would have
            # made over this step (no more evaluations): the next step takes the lower
            # order if its estimate is no larger (where a step is limited by stability,
            # not accuracy, the lower order's larger stability region pays), the higher
            # if its estimate is smaller or while the history is still filling up
            diff = w_corr - jnp.concatenate([jnp.zeros((3, 1), w_pred.dtype), w_pred], axis=1)
            sq = sum(jnp.sum(jnp.reshape(jnp.tensordot(diff.astype(x.dtype), x, axes=1), (3, -1)) ** 2, axis=1)
                     for x in jtu.tree_leaves(ks_c))
            sq = sq * ratio[orders - 1] ** 2
            lower = (k > 1) & (sq[0] <= sq[1])
            higher = (k == count) | ((k < count) & (sq[2] < sq[1]))
            k1 = jnp.where(lower, k - 1, jnp.where(higher, k + 1, k))
        else:
            k1 = k + 1
        k1 = jnp.clip(k1, 1, count1).astype(jnp.int32)

        dense_info = dict(y0=y0, nodes=nodes, ks=ks_c, count=k + 1)
        ts1 = jnp.concatenate([jnp.asarray(t1, ts.dtype)[None], ts[:-1]])
        fs1 = jtu.tree_map(lambda a, b: jnp.concatenate([a[None], b[:-1]]), f1, fs)
        return y1, y_error, dense_info, (ts1, fs1, count1, k1), dfx.RESULTS.successful

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def last_evaluation(self, solver_state) -> PyTree[Array]:
        """The vector field at the current time, from `solver_state`: the last
        evaluation of the last step (at its end point, the corrected value), which
        starts the next step."""
        return jtu.tree_map(lambda f: f[0], solver_state[1])


Adams.__init__.__doc__ = """**Arguments:**

- `order`: the method's highest order (that of its corrector), an integer in
    `[2, 7]`; it keeps `order - 1` past values of the vector field.
- `variable_order`: whether the order may go down (and up again) from step to step,
    by the estimates of the neighbouring orders; if `False` it only ramps up to
    `order`.
- `scaled_error`: whether the error estimate is the order-`k` corrector's (the
    predictor-corrector difference times the ratio of the error constants) rather
    than the predictor's (the difference itself).
"""
