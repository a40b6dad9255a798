"""Gait design as an optimisation problem: the ``[optimize]`` table of a config.

Tuned parameters live in box coordinates ``u in [0, 1]^n`` (``x = lo + u (hi - lo)``),
so one learning rate suits a gain of 200 and an angle of 0.08. The objective is a
weighted sum of terms, each a gait quantity of
:mod:`jaxwalk.analysis.sensitivity` at the fixed point ``z*(p)`` or a tuned
parameter itself (e.g. ``gamma`` with a target)::

    value:   w q                      target:  w (q - t)^2
    below:   w max(0, q - t)^2        above:   w max(0, t - q)^2

``evaluate`` returns the objective, its terms and its gradient in ``u`` (forward
mode; the fixed point by the implicit function theorem) in one compiled call.
"""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import optax

from .analysis.fixedpoint import linearise
from .analysis.sensitivity import SECOND_ORDER, basin_ingredients, basin_radius, failures, known_quantities, fixed_point, quantities
from .executables import program
from .params import replace
from .problem import Problem, problem  # noqa: F401  (re-exported: the [optimize] table)
from .status import OK

def to_u(prob: Problem, p) -> jnp.ndarray:
    """Box coordinates of ``p``'s tuned values (0 for a frozen ``[v, v]``)."""
    lo, hi = jnp.array(prob.lo), jnp.array(prob.hi)
    x = jnp.stack([getattr(p, k) for k in prob.names])
    return jnp.where(hi > lo, (x - lo) / jnp.where(hi > lo, hi - lo, 1.0), 0.0)


def params_at(prob: Problem, p0, u):
    """``p0`` with the tuned parameters at box coordinates ``u``."""
    return _at(p0, prob.names, jnp.array(prob.lo), jnp.array(prob.hi), u)


def optimiser(prob: Problem) -> optax.GradientTransformation:
    lr, n = prob.learning_rate, prob.iterations
    sched = {
        "constant": optax.constant_schedule(lr),
        "cosine": optax.cosine_decay_schedule(lr, max(n, 1)),
        "exponential": optax.exponential_decay(lr, max(n, 1), 0.1),
    }[prob.schedule]
    return getattr(optax, prob.optimizer)(learning_rate=sched)


def objective(prob: Problem, q: dict) -> tuple[jnp.ndarray, dict]:
    """``(sum of terms, {"<i>:<quantity>": term})`` from quantities ``q``."""
    out = {}
    for i, t in enumerate(prob.terms):
        v = q[t.quantity]
        out[f"{i}:{t.quantity}"] = t.weight * {
            "value": v,
            "target": (v - t.target) ** 2,
            "below": jnp.maximum(0.0, v - t.target) ** 2,
            "above": jnp.maximum(0.0, t.target - v) ** 2,
        }[t.kind]
    return sum(out.values()), out


class Evaluation(eqx.Module):
    quantities: dict  # every quantity of the model, and the tuned parameters
    jacobian: dict  # {name: (n,) d quantity / d u}
    z: jnp.ndarray  # (s,) fixed point
    dz: jnp.ndarray  # (s, n) d z* / d u (the IFT), the predictor of the next solve
    residual: jnp.ndarray  # |P(z*) - z*|_inf (inf if the step fails)
    status: jnp.ndarray
    eigenvalues: jnp.ndarray
    value: jnp.ndarray = None  # the objective, its terms and its gradient (n,)
    terms: dict = None
    grad: jnp.ndarray = None


def _at(p0, names, lo, hi, u):
    """``p0`` with the tuned ``names`` at box coordinates ``u``: ``lo + u (hi - lo)``."""
    x = lo + u * (hi - lo)
    return replace(p0, **{k: x[i] for i, k in enumerate(names)})


@program
def jet(model, names: tuple, p0, lo, hi, u, z0, solver, tol, samples, second=("spectral_radius",),
        basin=None) -> Evaluation:
    """Newton from ``z0`` at the tuned parameters ``names = lo + u (hi - lo)``, then
    the gait quantities and their derivatives in ``u``: every first-order one and
    the ``second``-order ones named (``SECOND_ORDER``: quantities of ``dP/dz``,
    whose derivative is second order). ``basin = (scale (s,), use (k,))``:
    ``basin_radius``'s units and margins (:func:`basin_of`).
    The compiled program depends on the model, the tuned names, the solver,
    ``samples`` and ``second`` only: objectives, targets, weights, bounds and start
    values are data."""
    every = tuple(k for k in known_quantities(model) if k not in SECOND_ORDER) + tuple(second)

    def f(u_):
        p = _at(p0, names, lo, hi, u_)
        z, _ = fixed_point(model, z0, p, solver, tol)
        # where Newton broke down (NaN), the status reported is the step's from the
        # guess (its failure), and the quantities are NaN
        finite = jnp.all(jnp.isfinite(z))
        q, extra = quantities(model, jnp.where(finite, z, z0), p, solver, every, samples, basin)
        q = {**{k: jnp.where(finite, v, jnp.nan) for k, v in q.items()}, **{k: getattr(p, k) for k in names}}
        if "eigenvalues" in extra:
            extra["eigenvalues"] = jnp.where(finite, extra["eigenvalues"], jnp.nan)
        return (q, z), (q, z, extra)

    (dq, dz), (q, z, extra) = jax.jacfwd(f, has_aux=True)(u)
    ok = (extra["status"] == OK) & jnp.all(jnp.isfinite(z))
    residual = jnp.where(ok, jnp.max(jnp.abs(extra["next"] - z)), jnp.inf)
    return Evaluation(q, dq, z, dz, residual, extra["status"], extra.get("eigenvalues"))


_ingredients = program(basin_ingredients)


def _central(model, prob, p0, u, ev, solver, second, basin, h=1e-4):
    """``(eigenvalues, {q: value}, {q: (n,) d q / d u})`` for the ``second``-order
    quantities by central differences of first-order programs along the IFT
    tangent: ``q(z* +- h dz*/du_j, u +- h e_j)``. The path ``z* + h dz*`` is off the
    fixed points by ``O(h^2)``, the same for ``+h`` and ``-h``, so the difference is
    still ``O(h^2)`` accurate."""
    def at(z, u_):
        p = params_at(prob, p0, u_)
        if "basin_radius" in second:
            J, m, G, owner = _ingredients(model, z, p, solver, prob.samples)
        else:
            J = linearise(model, z, p, solver)[0]
        eig = jnp.linalg.eigvals(J)
        q = {"spectral_radius": jnp.max(jnp.abs(eig))}
        if "basin_radius" in second:
            q["basin_radius"] = basin_radius(J, m, G, owner, basin)
        return q, eig

    q, eig = at(ev.z, u)
    d = {k: [] for k in second}
    for j in range(u.shape[0]):
        e = jnp.zeros_like(u).at[j].set(h)
        qp, qm = at(ev.z + ev.dz @ e, u + e)[0], at(ev.z - ev.dz @ e, u - e)[0]
        for k in second:
            d[k].append((qp[k] - qm[k]) / (2 * h))
    return eig, {k: q[k] for k in second}, {k: jnp.stack(v) for k, v in d.items()}


def basin_of(model, prob: Problem) -> tuple:
    """``(scale (s,), use (k,) bool)``: ``optimize.basin_scale`` (default ones) and
    which failure margins ``optimize.basin_margins`` counts (default all)."""
    names = failures(model)
    scale = jnp.array(prob.basin_scale) if prob.basin_scale else jnp.ones(len(model.section.coordinates))
    return scale, jnp.array([k in (prob.basin_margins or names) for k in names])


def second_order(prob: Problem) -> tuple[str, ...]:
    """The second-order quantities an evaluation computes: the spectral radius
    (always: the eigenvalues are reported) and ``basin_radius`` where the problem
    uses it (a term, a bound or a stopping rule)."""
    used = {t.quantity for t in prob.terms} | {k for k, _, _ in prob.require + prob.until}
    return tuple(k for k in SECOND_ORDER if k == "spectral_radius" or k in used)


def evaluate(model, prob: Problem, p0, u, z0, solver, tol) -> Evaluation:
    """:func:`jet`, then the objective, its terms and its gradient (chain rule
    through the quantities: the objective is outside the compiled program). With
    ``spectral_derivative = "central"`` the derivatives of the second-order
    quantities (:func:`second_order`) come from :func:`_central` (first-order
    programs only)."""
    exact = prob.spectral_derivative == "exact"
    second = second_order(prob)
    basin = basin_of(model, prob)
    ev = jet(model, prob.names, p0, jnp.array(prob.lo), jnp.array(prob.hi), u, z0, solver, tol,
             prob.samples, second if exact else (), basin)
    if not exact:
        eig, q2, d2 = _central(model, prob, p0, u, ev, solver, second, basin)
        ev = eqx.tree_at(lambda e: (e.quantities, e.jacobian, e.eigenvalues), ev,
                         ({**ev.quantities, **q2}, {**ev.jacobian, **d2}, eig), is_leaf=lambda x: x is None)
    q = {k: ev.quantities[k] for k in {t.quantity for t in prob.terms}}
    (val, terms), dval = jax.value_and_grad(lambda q_: objective(prob, q_), has_aux=True)(q)
    grad = sum(dval[k] * ev.jacobian[k] for k in q)
    return eqx.tree_at(lambda e: (e.value, e.terms, e.grad), ev, (val, terms, grad),
                       is_leaf=lambda x: x is None)


def valid(prob: Problem, ev: Evaluation) -> str | None:
    """``None`` if ``ev`` is a usable gait, else why not (one line)."""
    if int(ev.status) != OK:
        from .status import name
        return f"step fails ({name(ev.status)})"
    if not math.isfinite(float(ev.residual)) or float(ev.residual) > prob.accept_tol:
        return f"no fixed point (residual {float(ev.residual):.1e})"
    if not (math.isfinite(float(ev.value)) and bool(jnp.all(jnp.isfinite(ev.grad)))):
        return "objective or gradient not finite"
    for k, a, b in prob.require:
        v = float(ev.quantities[k])
        if not a <= v <= b:
            return f"{k} = {v:.4g} outside [{a}, {b}]"
    return None
