"""Natural-parameter continuation of a gait in one scalar parameter.

From a converged gait at ``p[name] = start``, step the parameter towards ``stop``;
predict the next fixed point by the secant of the last two, correct by Newton.
The corrector gives up where its residual has not halved in ``stall`` iterations
(:func:`~jaxwalk.analysis.fixedpoint.stalled`): from a predicted guess Newton
converges at least that fast, even at a fold, and a corrector that wanders (up to
``max_iter`` Jacobians) ends as not converged all the same. (The search for a
first gait from the given guess, which predicts nothing, has all ``max_iter``.)
A step whose Newton fails is halved (down to ``min_step``); when it still fails
the branch ends there — in natural-parameter continuation that is where a fold
is (the branch turns back) or the gait stops existing/walking. Bifurcations
between consecutive points are read off the eigenvalues: a real eigenvalue
crossing +1 (fold), crossing -1 (flip, period doubling), a complex pair crossing
the unit circle (Neimark-Sacker).
"""

import dataclasses

import jax.numpy as jnp
import numpy as np

from .fixedpoint import eigenvalues, find_gait, gait_status


@dataclasses.dataclass
class Branch:
    param: str
    values: list  # parameter values of the converged points
    states: list  # fixed points, (s,) each
    residuals: list
    eigenvalues: list  # complex arrays
    bifurcations: list  # {"type", "between": [a, b]}
    end: str  # why the branch ended: "reached" or a reason


def _unit_circle_counts(ev, tol=1e-9):
    ev = np.asarray(ev)
    real = np.abs(ev.imag) < 1e-9
    return (
        int(np.sum(real & (ev.real > 1 + tol))),
        int(np.sum(real & (ev.real < -1 - tol))),
        int(np.sum(~real & (np.abs(ev) > 1 + tol))),
    )


def bifurcations_between(ev_a, ev_b) -> list[str]:
    """Bifurcations between two consecutive points of a branch."""
    a, b = _unit_circle_counts(ev_a), _unit_circle_counts(ev_b)
    return [kind for kind, i, j in zip(("fold", "flip", "neimark_sacker"), a, b) if i != j]


def continue_gait(model, z0, p, solver, name: str, start: float, stop: float, points: int = 21,
                  tol: float = 1e-10, max_iter: int = 40, min_step: float | None = None,
                  callback=None, fold_tol: float = 0.05, stall: int | None = 6) -> Branch:
    """Continue the gait from guess ``z0`` over ``name`` in ``[start, stop]``.

    ``points`` sets the nominal step ``h = (stop - start) / (points - 1)``. If there
    is no gait at ``start`` (e.g. ``start`` lies beyond a fold), the parameter is
    stepped towards ``stop`` with the same guess until Newton converges; the branch
    is then followed both ways from there, back towards ``start`` (where it is lost
    marks the fold) and on to ``stop``. Points are returned in parameter order from
    ``start`` to ``stop``."""
    nominal = (stop - start) / (points - 1)
    min_step = abs(nominal) / 64 if min_step is None else min_step
    at = lambda v: dataclasses.replace(p, **{name: jnp.asarray(v, float)})

    def solve(v, guess, stall=None):
        g = find_gait(model, guess, at(v), solver, tol, max_iter, stall=stall)
        return g, gait_status(g, tol) == "converged"

    found, v0, notes = None, start, []
    for k in range(points):
        v0 = stop if k == points - 1 else start + k * nominal
        g, ok = solve(v0, jnp.asarray(z0, float))
        if ok:
            found = g
            break
        notes.append(f"{v0:.6g}: {gait_status(g, tol)}")
    branch = Branch(name, [], [], [], [], [], "reached")
    if found is None:
        branch.end = f"no gait found from the guess anywhere in [{start}, {stop}]"
        return branch
    points_ = {float(v0): found}

    def report():
        if callback is not None:
            callback(_assemble(branch, points_, start, stop))

    report()
    ends = []
    corrector = lambda v, guess: solve(v, guess, stall)  # from a predicted guess
    for target in ((start, stop) if v0 != start else (stop,)):
        if abs(target - v0) < 1e-15:
            continue
        ends.append(_march(corrector, points_, v0, found, target, abs(nominal), min_step, name, report))
    out = _assemble(branch, points_, start, stop)
    lost = [e for e, _ in ends if e != "reached"]
    out.end = "; ".join(lost) if lost else "reached"
    for _, where in ends:  # lost next to a multiplier near +1: a fold, marked as such
        if where is not None:
            v, v_fail = where
            ev = np.asarray(out.eigenvalues[out.values.index(v)])
            real = ev[np.abs(ev.imag) < 1e-9].real
            marked = any(b["type"] == "fold" and v in b["between"] for b in out.bifurcations)
            if real.size and np.min(np.abs(real - 1.0)) < fold_tol and not marked:
                out.bifurcations.append({"type": "fold", "between": [v, v_fail],
                                         "note": f"branch lost; a multiplier is {real[np.argmin(np.abs(real - 1))]:.4f}"})
    if notes:
        out.end = f"no gait at {name} in [{notes[0].split(':')[0]}, {notes[-1].split(':')[0]}] from the guess; " + out.end
    return out


def _march(solve, points_, v, g, target, h, min_step, name, report):
    """Follow the branch from ``(v, g)`` to ``target``, filling ``points_``."""
    sign, h_nominal = np.sign(target - v), h
    prev = None
    while (target - v) * sign > 1e-12:
        step = sign * min(h, abs(target - v))
        guess = np.asarray(g.z)
        if prev is not None:
            guess = guess + (guess - np.asarray(prev[1].z)) * (step / (v - prev[0]))
        g_new, ok = solve(v + step, jnp.asarray(guess))
        if not ok:
            if h / 2 < min_step:
                why = gait_status(g_new, 0.0)  # a failure name, or not_converged
                return (f"lost the branch beyond {name} = {v:.6g} ({why} at {name} = {v + step:.6g}: "
                        "a fold, or the gait stops walking there)"), (float(v), float(v + step))
            h = h / 2
            continue
        prev, v, g = (v, g), v + step, g_new
        points_[float(v)] = g
        report()
        h = min(2 * h, h_nominal)
    return "reached", None


def _assemble(branch: Branch, points_: dict, start, stop) -> Branch:
    """The branch's points in order from ``start`` to ``stop``, with bifurcations."""
    out = Branch(branch.param, [], [], [], [], [], branch.end)
    for v in sorted(points_, reverse=stop < start):
        g = points_[v]
        ev = eigenvalues(g.jacobian)
        if out.eigenvalues:
            for kind in bifurcations_between(out.eigenvalues[-1], ev):
                out.bifurcations.append({"type": kind, "between": [out.values[-1], float(v)]})
        out.values.append(float(v))
        out.states.append(np.asarray(g.z))
        out.residuals.append(float(g.residual))
        out.eigenvalues.append(ev)
    return out
