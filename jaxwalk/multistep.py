"""Linear multistep solvers written to diffrax's solver API.

diffrax ships Runge--Kutta methods, whose every step costs ``stages`` evaluations
of the vector field (six for :class:`diffrax.Tsit5`, first-same-as-last). A linear
multistep method reuses the vector field's values at the previous steps instead:
:class:`Adams` costs two evaluations per step at any order. Its history lives in
``solver_state`` as fixed-shape arrays with a count of valid entries (the pattern
of :class:`diffrax.LeapfrogMidpoint`), so that it works under ``jax.vmap`` with lanes
whose histories differ, and diffrax keeps it unchanged across a rejected step.
:class:`BDF`, for stiff stretches, keeps the solution's past values and a Jacobian
of the vector field, and solves each step's implicit formula by diffrax's chord
iteration (:class:`diffrax.VeryChord`) on it.

Nothing here depends on the rest of jaxwalk: the module could go upstream as is.
"""

import abc
from collections.abc import Callable
from typing import ClassVar

import diffrax as dfx
import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.lax as lax
import jax.numpy as jnp
import jax.tree_util as jtu
import optimistix as optx
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, ArrayLike, PyTree

__all__ = ["Adams", "AdamsInterpolation", "BDF", "BDFInterpolation", "integration_weights", "lagrange_weights"]


def _lagrange(nodes: Array, count: ArrayLike) -> tuple[Array, Array, Array]:
    """The Lagrange basis of the first ``count`` nodes in the monomial basis:
    ``coef[j, i]``, the coefficient of ``s^i`` in ``prod_{m != j, m valid} (s - nodes[m])``,
    its normalisation ``denom[j]`` (the product at ``nodes[j]``), and which nodes are
    valid. Elementwise operations only: no linear solve, which on a CPU is a library
    call per step, and one per lane under ``vmap``."""
    n = nodes.shape[0]
    j = jnp.arange(n)
    valid = j < count
    nodes = jnp.where(valid, nodes, 0.0)
    coef = jnp.zeros((n, n), nodes.dtype).at[:, 0].set(1.0)
    denom = jnp.ones((n,), nodes.dtype)
    for m in range(n):
        use = valid[m] & (j != m)
        times_s = jnp.concatenate([jnp.zeros((n, 1), nodes.dtype), coef[:, :-1]], axis=1)
        coef = jnp.where(use[:, None], times_s - nodes[m] * coef, coef)
        denom = jnp.where(use, denom * (nodes - nodes[m]), denom)
    denom = jnp.where(valid, denom, 1.0)  # (a node past count may coincide with a valid one)
    return coef, denom, valid


def integration_weights(nodes: Array, count: ArrayLike, sigma: ArrayLike) -> Array:
    r"""Quadrature weights of the polynomial interpolating at the first ``count`` nodes.

    Finds ``w`` with $\int_0^\sigma p(s)\,ds = \sum_j w_j\,p(\tau_j)$ for every
    polynomial $p$ of degree below ``count``: $w_j$ is the integral of the $j$-th
    Lagrange basis polynomial of the valid nodes (:func:`lagrange_weights` gives its
    value and derivative). The nodes past ``count`` get weight zero (their values
    may be anything finite), so that the number of valid nodes may be traced and
    differ between the lanes of a ``vmap``.

    **Arguments:**

    - `nodes`: shape `(N,)`, the interpolation nodes $\tau_j$ in units of the step
        (the step being $[0, 1]$); the first `count` must be distinct.
    - `count`: integer scalar in `[1, N]`, the number of valid nodes.
    - `sigma`: scalar, the upper limit of the integral.

    **Returns:**

    The weights, shape `(N,)`, zero past `count`.
    """
    coef, denom, valid = _lagrange(nodes, count)
    i = jnp.arange(nodes.shape[0])
    powers = jnp.asarray(sigma, nodes.dtype) ** (i + 1) / (i + 1)  # int_0^sigma s^i ds
    return jnp.where(valid, (coef @ powers) / denom, 0.0)


def lagrange_weights(nodes: Array, count: ArrayLike, sigma: ArrayLike, derivative: bool = False) -> Array:
    r"""Weights of the polynomial interpolating at the first ``count`` nodes, at ``sigma``:
    $p(\sigma) = \sum_j w_j\,p(\tau_j)$ (or $p'(\sigma)$, with ``derivative``) for every
    polynomial $p$ of degree below ``count``. Arguments and result as
    :func:`integration_weights`'."""
    coef, denom, valid = _lagrange(nodes, count)
    i = jnp.arange(nodes.shape[0])
    sigma = jnp.asarray(sigma, nodes.dtype)
    if derivative:
        powers = i * sigma ** jnp.maximum(i - 1, 0)  # d/ds s^i
    else:
        powers = sigma**i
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


def _filled(t0, value, k: int):
    """A history of ``k`` entries, every one ``(t0, value)``: times ``(k,)`` and a
    PyTree of shape ``(k, *value.shape)``."""
    ts = jnp.full((k,), t0, dtype=jnp.result_type(t0, float))
    return ts, jtu.tree_map(lambda v: jnp.broadcast_to(v, (k,) + jnp.shape(v)), value)


def _pushed(ts, values, t1, value):
    """The history ``(ts, values)`` (newest first) with ``(t1, value)`` in front and
    its oldest entry dropped."""
    ts1 = jnp.concatenate([jnp.asarray(t1, ts.dtype)[None], ts[:-1]])
    return ts1, jtu.tree_map(lambda v, old: jnp.concatenate([v[None], old[:-1]]), value, values)


def _safe_step(t0, t1):
    """``t1 - t0``, but one where it is zero (a lane of a batch that is done runs
    its steps over an empty interval; its results are discarded)."""
    h = t1 - t0
    return jnp.where(h == 0, jnp.ones_like(h), h)


class _StepPolynomial(dfx.AbstractLocalInterpolation):
    """A step's dense output as ``y0`` plus a polynomial increment at ``sigma = (t -
    t0) / (t1 - t0)`` (the two solvers' only difference: :meth:`increment`)."""

    t0: eqx.AbstractVar[ArrayLike]
    t1: eqx.AbstractVar[ArrayLike]
    y0: eqx.AbstractVar[PyTree[Array]]

    @abc.abstractmethod
    def increment(self, sigma: Array) -> PyTree[Array]:
        """The solution at ``sigma`` less ``y0``."""

    def evaluate(self, t0: ArrayLike, t1: ArrayLike | None = None, left: bool = True) -> PyTree[Array]:
        del left
        if t1 is not None:
            return jtu.tree_map(lambda a, b: a - b, self.evaluate(t1), self.evaluate(t0))
        sigma = (t0 - self.t0) / _safe_step(self.t0, self.t1)
        return jtu.tree_map(lambda y, d: y + d, self.y0, self.increment(sigma))


class AdamsInterpolation(_StepPolynomial):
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

    def increment(self, sigma):
        return _combine(integration_weights(self.nodes, self.count, sigma), self.ks)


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
        one = jnp.asarray(1, dtype=jnp.int32)
        return *_filled(t0, f0, self.history), one, one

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
        ts1, fs1 = _pushed(ts, fs, t1, f1)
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


class BDFInterpolation(_StepPolynomial):
    r"""Dense output of a :class:`BDF` step: the polynomial the step's formula
    differentiates, interpolating the solution at the step's end and at the history's
    times, so that it is exactly the step's solution at `t1` and of the step's order.

    **Arguments:**

    - `t0`, `t1`: the step.
    - `y0`: the solution at `t0`.
    - `nodes`: shape `(N,)`, the nodes in units of the step, `(t_j - t0) / (t1 - t0)`
        (the step's end first, then the history).
    - `deltas`: PyTree of shape `(N, *y.shape)`: the solution at each node less `y0`.
    - `count`: integer scalar, the number of valid nodes.
    """

    t0: ArrayLike
    t1: ArrayLike
    y0: PyTree[Array]
    nodes: Array
    deltas: PyTree[Array]
    count: Array

    def increment(self, sigma):
        return _combine(lagrange_weights(self.nodes, self.count, sigma), self.deltas)


class BDF(dfx.AbstractImplicitSolver, dfx.AbstractAdaptiveSolver):
    r"""Variable-step, variable-coefficient backward differentiation formulae,
    orders 1 to `order`, with a chord Newton iteration whose Jacobian is kept across
    steps.

    A step of order $k$ finds $y_1$ with $p'(t_1) = f(t_1, y_1)$, where $p$ is the
    polynomial through $y_1$ and the last $k$ values of the solution (for any
    spacing: :func:`lagrange_weights`). The iteration starts from the predictor (the
    polynomial through the last $k + 1$ values, extrapolated to $t_1$; Euler's from
    the first value) and is diffrax's chord method (:class:`diffrax.VeryChord`, from
    `root_finder`), its matrix $d_0 I - h J$ formed each step from a Jacobian $J$ of
    the vector field kept in `solver_state`: evaluated (`jax.jacfwd`) at the start,
    after every jump, and again, inside the step, whenever the iteration fails to
    converge with the kept one (that second try failing too, the step is rejected:
    its error is infinite). A step costs the iteration's evaluations (one or two
    where the Jacobian is fresh enough) and one LU factorisation.

    The error estimate is the corrector--predictor difference $y_1 - y_p$ times
    $1 / (1 + d_0 c)$, with $d_0$ the formula's weight of $y_1$ and $c$ the predictor's
    span in units of the step (for constant steps $c = k + 1$ and $d_0 = \sum_{j \le k} 1/j$):
    the local error of the order-$k$ formula, for any spacing. The order ramps up from 1
    (backward Euler) by one per accepted step to `order`, at the start and after every
    jump; a rejected step leaves the history as it was.

    `solver_state` is `(ts, ys, count, f0, jac)`: `ts` shape `(K,)` the history's times
    (newest first, `ts[0]` the current time), `ys` a PyTree of shape `(K, *y.shape)` the
    solution there, `count` the number of valid entries, `f0` the vector field at the
    start (the first predictor's), `jac` shape `(n, n)` the kept Jacobian of the
    flattened field; `K = order + 1`.

    For an ODE (a term whose control is the scalar step). Forward mode
    differentiates it (`jax.jacfwd`, [`diffrax.ForwardMode`][]): each
    step's root by the implicit function theorem (optimistix's), the kept Jacobian
    held constant (it only steers the iteration). Meant for stiff problems whose
    state is small (the Jacobian is dense).

    ??? cite "Reference"

        ```bibtex
        @book{hairer1996solving,
            title={Solving Ordinary Differential Equations II: Stiff and
                   Differential-Algebraic Problems},
            author={Hairer, E. and Wanner, G.},
            edition={2},
            year={1996},
            publisher={Springer},
            note={Section III.5, variable step size multistep methods},
        }
        ```
    """

    term_structure: ClassVar = dfx.AbstractTerm
    interpolation_cls: ClassVar[Callable[..., BDFInterpolation]] = BDFInterpolation

    max_order: int = eqx.field(static=True)
    root_finder: optx.AbstractRootFinder
    root_find_max_steps: int = eqx.field(static=True)

    def __init__(self, order: int = 5, root_finder: optx.AbstractRootFinder | None = None,
                 root_find_max_steps: int = 4):
        if not isinstance(order, int) or not 1 <= order <= 5:
            raise ValueError(f"BDF: order must be an integer in [1, 5], got {order!r}")
        self.max_order = order
        self.root_finder = (dfx.with_stepsize_controller_tols(dfx.VeryChord)()
                            if root_finder is None else root_finder)
        self.root_find_max_steps = root_find_max_steps

    def order(self, terms):
        return self.max_order

    @property
    def history(self) -> int:
        """The number of past values of the solution kept, `order + 1`."""
        return self.max_order + 1

    def _jacobian(self, terms, t, y, args):
        flat, unravel = ravel_pytree(y)
        fn = lambda v: ravel_pytree(terms.vf(t, unravel(v), args))[0]
        return lax.stop_gradient(jax.jacfwd(fn)(lax.stop_gradient(flat)))

    def init(self, terms, t0, t1, y0, args):
        del t1
        return self._start(terms, t0, y0, args)

    def _start(self, terms, t0, y0, args):
        f0 = terms.vf(t0, y0, args)
        return *_filled(t0, y0, self.history), jnp.asarray(1, dtype=jnp.int32), f0, self._jacobian(terms, t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        if made_jump is not False:
            solver_state = lax.cond(made_jump, lambda s: self._start(terms, t0, y0, args), lambda s: s, solver_state)
        ts, ys, count, f0, jac = solver_state
        h = _safe_step(t0, t1)
        control = terms.contr(t0, t1)
        tau = (ts - t0) / h  # (K,) the history in units of the step; tau[0] = 0
        k = jnp.clip(count - 1, 1, self.max_order)  # this step's order
        # every polynomial is written in increments from y0 (its weights summing to 1,
        # their derivatives to 0): a coordinate the field holds still stays bitwise
        # constant, as under an explicit method (sums of the values themselves would
        # move it by rounding, ~1e-14 a step for values ~1)
        deltas = jtu.tree_map(lambda a, y: a - y[None], ys, y0)
        # the predictor: the polynomial through the last k + 1 values (Euler's from the first)
        w_pred = lagrange_weights(tau, k + 1, 1.0)
        step_pred = jtu.tree_map(lambda a, b: jnp.where(count == 1, a, b),
                                 terms.prod(f0, control), _combine(w_pred, deltas))
        y_pred = jtu.tree_map(lambda y, u: y + u, y0, step_pred)
        span = jnp.where(count == 1, 1.0, 1.0 - tau[k])  # (the first predictor's: a double node at 0)
        # the corrector: p'(1) = h f(t1, y1), p through y1 (node 1) and the last k values
        nodes = jnp.concatenate([jnp.ones((1,), tau.dtype), tau])
        d = lagrange_weights(nodes, k + 1, 1.0, derivative=True)  # (K + 1,)
        flat_pred, unravel = ravel_pytree(y_pred)
        flat_y0 = ravel_pytree(y0)[0]
        flat_past = ravel_pytree(_combine(d[1:], deltas))[0]

        def residual(v, a):
            del a
            f = ravel_pytree(terms.vf_prod(t1, unravel(v), args, control))[0]
            return d[0] * (v - flat_y0) + flat_past - f

        def solve(jac):
            eye = jnp.eye(flat_pred.shape[0], dtype=flat_pred.dtype)
            matrix = lax.stop_gradient(d[0] * eye - control * jac)  # an ODE's scalar control
            state = self.root_finder.init(lambda v, a: (matrix @ v, None), lax.stop_gradient(flat_pred), None,
                                          options={}, f_struct=jax.eval_shape(lambda: flat_pred),
                                          aux_struct=None, tags=frozenset())
            state = eqxi.nondifferentiable(state, name="BDF chord state")
            sol = optx.root_find(residual, self.root_finder, flat_pred, None, options=dict(init_state=state),
                                 throw=False, max_steps=self.root_find_max_steps)
            return sol.value, sol.result == optx.RESULTS.successful

        def retry(carry):
            _, _, _, tries = carry
            fresh = self._jacobian(terms, t1, y_pred, args)
            v, ok = solve(fresh)
            return v, ok, fresh, tries + 1

        v1, ok = solve(jac)
        v1, ok, jac1, _ = lax.while_loop(lambda c: (~c[1]) & (c[3] < 1), retry, (v1, ok, jac, 0))
        y1 = unravel(v1)
        scale = 1.0 / (1.0 + d[0] * span)
        y_error = jtu.tree_map(lambda a, b: jnp.where(ok, scale * (a - b), jnp.inf), y1, y_pred)

        deltas_c = jtu.tree_map(lambda a, b, y: jnp.concatenate([(a - y)[None], b]), y1, deltas, y0)
        dense_info = dict(y0=y0, nodes=nodes, deltas=deltas_c, count=k + 1)
        ts1, ys1 = _pushed(ts, ys, t1, y1)
        count1 = jnp.minimum(count + 1, self.history).astype(jnp.int32)
        return y1, y_error, dense_info, (ts1, ys1, count1, f0, jac1), dfx.RESULTS.successful

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)


BDF.__init__.__doc__ = """**Arguments:**

- `order`: the highest order, an integer in `[1, 5]`; it keeps `order + 1` past
    values of the solution.
- `root_finder`: the iteration of each step, a [`diffrax.VeryChord`][] (its
    tolerances by default the step-size controller's).
- `root_find_max_steps`: the iteration's most steps before the Jacobian is
    evaluated afresh (once) or the step rejected.
"""
