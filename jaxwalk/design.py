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
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import optax

from .analysis.fixedpoint import linearise
from .analysis.sensitivity import QUANTITIES, fixed_point, quantities
from .config import ConfigError
from .params import replace, specs
from .simulate import step
from .status import OK

KINDS = ("value", "target", "below", "above")
SCHEDULES = ("constant", "cosine", "exponential")


@dataclass(frozen=True)
class Term:
    quantity: str
    weight: float
    kind: str
    target: float


@dataclass(frozen=True)
class Problem:
    names: tuple[str, ...]  # tuned parameters
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    terms: tuple[Term, ...]
    require: tuple[tuple[str, float, float], ...]  # hard bounds on trial gaits
    optimizer: str
    learning_rate: float
    schedule: str
    iterations: int
    max_halvings: int
    accept_tol: float  # residual a trial fixed point must reach
    samples: int  # points per domain for sampled quantities
    spectral_derivative: str = "exact"  # or "central" (see evaluate)
    until: tuple[tuple[str, float, float], ...] = ()  # stop once an accepted gait meets these

    def to_u(self, p) -> jnp.ndarray:
        """Box coordinates of ``p``'s tuned values (0 for a frozen ``[v, v]``)."""
        lo, hi = jnp.array(self.lo), jnp.array(self.hi)
        x = jnp.stack([getattr(p, k) for k in self.names])
        return jnp.where(hi > lo, (x - lo) / jnp.where(hi > lo, hi - lo, 1.0), 0.0)

    def params(self, p0, u):
        return _at(p0, self.names, jnp.array(self.lo), jnp.array(self.hi), u)

    def optimiser(self) -> optax.GradientTransformation:
        lr, n = self.learning_rate, self.iterations
        sched = {
            "constant": optax.constant_schedule(lr),
            "cosine": optax.cosine_decay_schedule(lr, max(n, 1)),
            "exponential": optax.exponential_decay(lr, max(n, 1), 0.1),
        }[self.schedule]
        return getattr(optax, self.optimizer)(learning_rate=sched)


def _float(where, v, lo=-math.inf, hi=math.inf):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not lo <= v <= hi:
        raise ConfigError(f"{where}: expected a finite number in [{lo}, {hi}], got {v!r}")
    return float(v)


def _choice(where, v, options):
    if v not in options:
        raise ConfigError(f"{where}: one of {', '.join(options)}, got {v!r}")
    return v


def problem(cfg) -> Problem:
    """Validate ``cfg.raw["optimize"]`` against the model (one-line errors)."""
    raw = cfg.raw.get("optimize")
    if not isinstance(raw, dict):
        raise ConfigError("optimize: the config has no [optimize] table")
    allowed = {"tune", "objective", "require", "optimizer", "learning_rate", "schedule",
               "iterations", "max_halvings", "accept_tol", "samples", "spectral_derivative", "until"}
    for k in raw:
        if k not in allowed:
            raise ConfigError(f"optimize.{k}: unknown key (allowed: {', '.join(sorted(allowed))})")
    model, sp = cfg.model, specs(cfg.module.Params)
    known = {**QUANTITIES(model), **{k: "the parameter itself" for k in raw.get("tune", {}) or {}}}
    tune = raw.get("tune")
    if not isinstance(tune, dict) or not tune:
        raise ConfigError("optimize.tune: expected a table {param = [lo, hi], ...} with at least one entry")
    lo, hi = [], []
    for k, b in tune.items():
        if k not in sp or k in ("lambda_zeroing", "fall_height"):
            raise ConfigError(f"optimize.tune.{k}: not a tunable parameter of {cfg.model_name}")
        if not isinstance(b, list) or len(b) != 2:
            raise ConfigError(f"optimize.tune.{k}: expected [lo, hi]")
        a, c = (_float(f"optimize.tune.{k}", v) for v in b)
        s = sp[k]
        if not a <= c or (s["lo"] is not None and a < s["lo"]) or (s["hi"] is not None and c > s["hi"]):
            raise ConfigError(f"optimize.tune.{k}: need lo <= hi (lo = hi: frozen) inside the parameter's own bounds "
                              f"[{s['lo']}, {s['hi']}], got [{a}, {c}]")
        if not a <= float(getattr(cfg.params, k)) <= c:
            raise ConfigError(f"optimize.tune.{k}: the start value {float(getattr(cfg.params, k))} is outside [{a}, {c}]")
        lo.append(a)
        hi.append(c)
    objective = raw.get("objective")
    if not isinstance(objective, list) or not objective:
        raise ConfigError("optimize.objective: expected a list of [[optimize.objective]] tables")
    terms = []
    for i, t in enumerate(objective):
        w = f"optimize.objective[{i}]"
        if not isinstance(t, dict) or t.get("quantity") not in known:
            raise ConfigError(f"{w}.quantity: one of {', '.join(known)}, got {t.get('quantity') if isinstance(t, dict) else t!r}")
        extra = set(t) - {"quantity", "weight", "kind", "target"}
        if extra:
            raise ConfigError(f"{w}.{sorted(extra)[0]}: unknown key")
        kind = t.get("kind", "value")
        if kind not in KINDS:
            raise ConfigError(f"{w}.kind: one of {', '.join(KINDS)}, got {kind!r}")
        if kind != "value" and "target" not in t:
            raise ConfigError(f"{w}.target: needed for kind {kind!r}")
        terms.append(Term(t["quantity"], _float(f"{w}.weight", t.get("weight", 1.0)), kind,
                          _float(f"{w}.target", t.get("target", 0.0))))
    def _bounds(key):
        req = raw.get(key, {})
        if not isinstance(req, dict):
            raise ConfigError(f"optimize.{key}: expected a table {{quantity = [lo, hi]}}")
        out = []
        for k, b in req.items():
            if k not in known or not isinstance(b, list) or len(b) != 2:
                raise ConfigError(f"optimize.{key}.{k}: expected a gait quantity = [lo, hi]")
            out.append((k, _float(f"optimize.{key}.{k}", b[0]), _float(f"optimize.{key}.{k}", b[1])))
        return tuple(out)

    opt = raw.get("optimizer", "adam")
    if not isinstance(opt, str) or not callable(getattr(optax, opt, None)):
        raise ConfigError(f"optimize.optimizer: not an optax optimiser: {opt!r}")
    sched = raw.get("schedule", "constant")
    if sched not in SCHEDULES:
        raise ConfigError(f"optimize.schedule: one of {', '.join(SCHEDULES)}, got {sched!r}")

    def _int(k, d, lo, hi):
        v = raw.get(k, d)
        if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
            raise ConfigError(f"optimize.{k}: expected an integer in [{lo}, {hi}], got {v!r}")
        return v

    return Problem(
        tuple(tune), tuple(lo), tuple(hi), tuple(terms), _bounds("require"), opt,
        _float("optimize.learning_rate", raw.get("learning_rate", 0.02), 0.0, 10.0), sched,
        _int("iterations", 50, 0, 100_000), _int("max_halvings", 5, 0, 30),
        _float("optimize.accept_tol", raw.get("accept_tol", 1e-9), 0.0, 1.0), _int("samples", 41, 3, 10_000),
        _choice("optimize.spectral_derivative", raw.get("spectral_derivative", "exact"), ("exact", "central")),
        _bounds("until"),
    )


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


@eqx.filter_jit
def jet(model, names: tuple, p0, lo, hi, u, z0, solver, tol, samples, spectral=True) -> Evaluation:
    """Newton from ``z0`` at the tuned parameters ``names = lo + u (hi - lo)``, then
    every gait quantity and its derivative in ``u`` (``spectral=False``: all but the
    spectral radius, whose derivative is second order). The compiled program
    depends on the model, the tuned names, the solver and ``samples`` only:
    objectives, targets, weights, bounds and start values are data."""
    every = tuple(k for k in QUANTITIES(model) if spectral or k != "spectral_radius")

    def f(u_):
        p = _at(p0, names, lo, hi, u_)
        z, _ = fixed_point(model, z0, p, solver, tol)
        q, extra = quantities(model, z, p, solver, every, samples)
        q = {**q, **{k: getattr(p, k) for k in names}}
        return (q, z), (q, z, extra)

    (dq, dz), (q, z, extra) = jax.jacfwd(f, has_aux=True)(u)
    p = _at(p0, names, lo, hi, u)
    # where Newton broke down (NaN), report the step from the guess: its failure
    z_at = jnp.where(jnp.all(jnp.isfinite(z)), z, z0)
    z1, info = step(model, z_at, p, solver)
    ok = (info.status == OK) & jnp.all(jnp.isfinite(z))
    residual = jnp.where(ok, jnp.max(jnp.abs(z1 - z)), jnp.inf)
    return Evaluation(q, dq, z, dz, residual, info.status, extra.get("eigenvalues"))


def _central_spectral(model, prob, p0, u, ev, solver, h=1e-4):
    """The spectral radius and its derivative in ``u`` by central differences of the
    forward-mode Jacobian along the IFT tangent: ``rho(J(z* +- h dz*/du_j, u +- h
    e_j))``. The path ``z* + h dz*`` is off the fixed points by ``O(h^2)``, the
    same for ``+h`` and ``-h``, so the difference is still ``O(h^2)`` accurate."""
    rho = lambda z, u_: jnp.max(jnp.abs(jnp.linalg.eigvals(linearise(model, z, prob.params(p0, u_), solver)[0])))
    J = linearise(model, ev.z, prob.params(p0, u), solver)[0]
    eig = jnp.linalg.eigvals(J)
    d = []
    for j in range(u.shape[0]):
        e = jnp.zeros_like(u).at[j].set(h)
        d.append((rho(ev.z + ev.dz @ e, u + e) - rho(ev.z - ev.dz @ e, u - e)) / (2 * h))
    return eig, jnp.max(jnp.abs(eig)), jnp.stack(d)


def evaluate(model, prob: Problem, p0, u, z0, solver, tol) -> Evaluation:
    """:func:`jet`, then the objective, its terms and its gradient (chain rule
    through the quantities: the objective is outside the compiled program). With
    ``spectral_derivative = "central"`` the spectral radius's derivative comes from
    :func:`_central_spectral` (first-order programs only)."""
    exact = prob.spectral_derivative == "exact"
    ev = jet(model, prob.names, p0, jnp.array(prob.lo), jnp.array(prob.hi), u, z0, solver, tol,
             prob.samples, exact)
    if not exact:
        eig, rho, drho = _central_spectral(model, prob, p0, u, ev, solver)
        ev = eqx.tree_at(lambda e: (e.quantities, e.jacobian, e.eigenvalues), ev,
                         ({**ev.quantities, "spectral_radius": rho},
                          {**ev.jacobian, "spectral_radius": drho}, eig), is_leaf=lambda x: x is None)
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
