"""Unilateral contacts: the transitions of a graph of modes that complementarity picks.

A walker's *unilateral constraints* (:class:`Unilateral`) are contact points (a
point that may rest on the ground, ``y = 0``) and joint stops (a relative angle
that may rest at 0, ``>= 0`` otherwise). In each mode every one of them is either
*active* (held, with a force or a stop torque that must stay ``>= 0``) or inactive
(a gap, a height or an angle, that must stay ``>= 0``). So every mode has one edge
per constraint: its force where it is active (a *release* when it falls to 0), its
gap where it is not (a *touchdown* when it closes, with a plastic impact).

After an edge fires, the next mode is the one that satisfies complementarity among
the *candidates* the model declares for that edge (:class:`Edge`): each candidate is
a mode and whether legs are relabelled; a touchdown's candidate takes a plastic
impact onto its own active set (eqs. 9-10, in the floating model of the whole
chain: the root free, every active point held in x and y, every active stop held),
a release's none. A candidate is *consistent* when its impulses push (normal
impulses and stop impulses ``>= 0``), the constraints the impact leaves out separate
(their rates ``>= 0``), and at its entry every active force is ``>= 0`` and every gap
``>= 0``. Exactly one must be: none is ``inconsistent``, two are ``ambiguous``,
named statuses, never a guess. An edge without candidates ends the step with the
status the model names for it (``scuff`` for a swing foot striking where no landing
is declared, ``undeclared`` for the rest). A candidate whose sticking impulse needs
more friction than ``mu`` is ``slip`` (there is no sliding model).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..mechanics import point_mass_terms
from ..status import CODE, OK
from .chain import Chain, angles_of


class Unilateral(eqx.Module):
    """A walker's unilateral constraints over its :class:`~jaxwalk.hybrid.chain.Chain`:
    ``points`` (names of contact points, each on a ``foot``), ``stops`` (``(name,
    (i, j))``: the relative angle ``a_i - a_j >= 0``), ``swap`` (the link permutation
    that relabels the legs), ``swapped`` (each constraint's name after it) and
    ``latched`` (stops that are locked, not stops, where a mode holds them: their
    torque may take either sign, and they have no edge there)."""

    points: tuple[tuple[str, str], ...]  # (point, foot)
    stops: tuple[tuple[str, tuple[int, int]], ...]
    swap: tuple[int, ...]
    swapped: dict
    latched: tuple[str, ...] = ()

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, _ in self.points) + tuple(n for n, _ in self.stops)

    def rows(self) -> tuple[tuple[str, int | None], ...]:
        """The impact's candidate rows: each point's x and y, then each stop."""
        return tuple((n, ax) for n, _ in self.points for ax in (0, 1)) + tuple((n, None) for n, _ in self.stops)

    def impact_rows(self, active) -> np.ndarray:
        """Which candidate rows hold the active set ``active`` (a set of names): a
        point's x and y, but one foot's second point its y alone (a rigid foot held
        at two points has three independent rows)."""
        use, seen = [], set()
        for n, foot in self.points:
            on = n in active
            use += [on and foot not in seen, on]
            if on:
                seen.add(foot)
        return np.asarray(use + [n in active for n, _ in self.stops])

    def pushing_rows(self, active, latched) -> np.ndarray:
        """The rows of ``active`` whose impulse must push: points' normals, stops not
        in ``latched``."""
        return np.asarray([n in active and ax == 1 for n, ax in self.rows()[: 2 * len(self.points)]]
                          + [n in active and n not in latched for n, _ in self.stops])

    def gaps(self, chain: Chain, a, root, p):
        """Every constraint's gap ``(K,)`` at link angles ``a``: heights, stop angles."""
        f = chain.points(a, root, p)
        return jnp.stack([f[n][1] for n, _ in self.points] + [a[i] - a[j] for _, (i, j) in self.stops])


class Edge(eqx.Module):
    """What a mode's edge leads to: ``candidates`` (``(mode, swap legs, impact)``:
    ``impact`` names the mode whose active set a touchdown's impact holds, ``None``
    for the candidate's own; a constraint it holds that the candidate does not is let
    go at once, its velocity zero, if its gap accelerates open; none: the step ends
    with ``status``)."""

    candidates: tuple[tuple[str, bool, str | None], ...] = ()
    status: str = "undeclared"


def columns(unilateral: Unilateral, modes: tuple, active: dict, edges: dict, charts: dict,
            n_coords: int, max_candidates: int) -> dict:
    """The transition's table columns, one row per mode (NumPy): for each of the mode's
    edges (one per constraint) and each of up to ``max_candidates`` candidates, the
    target mode (-1: none), whether it impacts, whether it swaps, the impact rows and
    those whose impulse must push, the constraints whose separation the impact must
    leave (closed, not held), those it holds but lets go (their gaps must accelerate
    open); the edge's status, whether it can fire (not a latched stop); and each
    mode's ``pick`` (the link each coordinate reads)."""
    names, K, R, C = unilateral.names, len(unilateral.names), len(unilateral.rows()), max_candidates
    index = {m: i for i, m in enumerate(modes)}
    sw = lambda s: {unilateral.swapped[c] for c in s}  # noqa: E731
    keys = ("cand", "cand_via", "cand_impact", "cand_swap", "cand_rows", "cand_push", "cand_check", "cand_release")
    out = {k: [] for k in keys + ("edge_code", "edge_on", "pick", "constraint_active")}
    for m in modes:
        act = set(active[m])
        out["constraint_active"].append([c in act for c in names])
        out["edge_on"].append([not (c in act and c in unilateral.latched) for c in names])
        pick = [-1] * n_coords
        for link, k in enumerate(charts[m].angles):
            if k >= 0 and pick[k] < 0:
                pick[k] = link
        out["pick"].append(pick)
        rows = {k: [] for k in keys}
        codes = []
        for c in names:
            edge = edges[m].get(c, Edge())
            touchdown = c not in act
            closed = act | {c}
            cands = list(edge.candidates)
            if len(cands) > C:
                raise ValueError(f"mode {m}, edge {c}: more than {C} candidates")
            codes.append(CODE[edge.status] if not cands else OK)
            for slot in range(C):
                if slot < len(cands):
                    target, swap, imp = cands[slot]
                    label = (lambda s_: sw(s_) if swap else set(s_))  # in this mode's labels  # noqa: E731
                    mode_set, held = label(active[target]), label(active[imp or target])
                    if not mode_set <= held <= closed:
                        raise ValueError(f"mode {m}, edge {c}: candidate {target} (impact {imp or target}) "
                                         f"holds what is not closed or not impacted")
                    rows["cand"].append(index[target])
                    rows["cand_via"].append(index[imp or target])
                    rows["cand_impact"].append(touchdown)
                    rows["cand_swap"].append(swap)
                    rows["cand_rows"].append(unilateral.impact_rows(held))
                    # the target's latched stops, in this mode's labels, hold either way
                    rows["cand_push"].append(unilateral.pushing_rows(held, label(unilateral.latched)))
                    rows["cand_check"].append([n in closed and n not in held for n in names])
                    gone = held - mode_set  # let go at once: in the target's labels
                    rows["cand_release"].append([n in (sw(gone) if swap else gone) for n in names])
                else:
                    rows["cand"].append(-1)
                    rows["cand_via"].append(0)
                    rows["cand_impact"].append(False)
                    rows["cand_swap"].append(False)
                    rows["cand_rows"].append(np.zeros(R, bool))
                    rows["cand_push"].append(np.zeros(R, bool))
                    rows["cand_check"].append([False] * K)
                    rows["cand_release"].append([False] * K)
        for k, v in rows.items():
            out[k].append(np.asarray(v).reshape((K, C) + np.asarray(v).shape[1:]))
        out["edge_code"].append(codes)
    return out


def _floating(chain: Chain, unilateral: Unilateral, root, p):
    """The floating model: ``q = (x, y, a (A,))`` -> (the masses' positions (2k,), the
    candidate rows (R,))."""
    def positions(q):
        a, base = q[2:], q[:2]
        f = chain.points(a, root, p)
        rows = []
        for n, ax in unilateral.rows():
            if ax is None:
                i, j = dict(unilateral.stops)[n]
                rows.append(a[i] - a[j])
            else:
                rows.append(f[n][ax] + base[ax])
        return (f["masses"] + base).reshape(-1), jnp.stack(rows)

    return positions


def floating(chain: Chain, unilateral: Unilateral, root, a, p):
    """``(M (A+2, A+2), E (R, A+2))`` of the floating model at link angles ``a``: its
    mass matrix and the candidate rows' Jacobian."""
    positions = _floating(chain, unilateral, root, p)
    Jm, E = jax.jacfwd(positions)(jnp.concatenate([jnp.zeros(2), a]))
    M = point_mass_terms(Jm, jnp.zeros(Jm.shape[0]), chain.masses(p), chain.gravity(p))[0]
    return M, E


def impact(M, E, ad, rows):
    """A plastic impact of the whole chain (its root free) onto the candidate rows
    ``rows`` ``(R,)``, ``M`` and ``E`` the floating model's (:func:`floating`):
    ``(post-impact link rates (A,), impulses (R,), every row's rate after (R,))``; the
    chain's link rates ``ad`` before, its root at rest."""
    qd = jnp.concatenate([jnp.zeros(2), ad])
    w = jnp.where(rows, 1.0, 0.0)
    Em = w[:, None] * E
    MinvET = jnp.linalg.solve(M, Em.T)
    G = Em @ MinvET + jnp.diag(1.0 - w)
    impulse = -jnp.linalg.solve(G, Em @ qd)
    qd1 = qd + MinvET @ impulse
    return qd1[2:], impulse, E @ qd1


def transition(unilateral: Unilateral, tol: float, modes, d, e, t, x, p):
    """A graph table's transition (:meth:`jaxwalk.hybrid.Modes.transition`): edge ``e``
    of mode ``d`` crossed at ``(t, x)``. Every candidate is evaluated at once
    (``vmap``); see the module docstring."""
    r, chain = modes.row(d), modes.chain
    n = x.shape[0] // 2
    a = angles_of(r["angles"], x[:n], chain.fixed)
    ad = angles_of(r["angles"], x[n:], 0.0)
    names = unilateral.names
    row_of = np.asarray([unilateral.rows().index((c, 1)) if c in dict(unilateral.points) else
                         unilateral.rows().index((c, None)) for c in names])  # each constraint's rate row
    perm = jnp.asarray(unilateral.swap)

    def state(m, a2, ad2):  # noqa: E306
        """The padded state of mode ``m`` at link angles ``a2`` and rates ``ad2``."""
        pick = modes.row(m)["pick"]
        take = lambda v: jnp.where(pick >= 0, v[jnp.maximum(pick, 0)], 0.0)  # noqa: E731
        return jnp.concatenate([take(a2), take(ad2)])

    x_rows = jnp.asarray([ax == 0 for _, ax in unilateral.rows()])  # tangential: sticking friction
    M, E = floating(chain, unilateral, r["root"], a, p)  # every candidate's impact model

    def one(k):
        target = r["cand"][e, k]
        hit = r["cand_impact"][e, k]
        swap = r["cand_swap"][e, k]
        m2, via = jnp.maximum(target, 0), r["cand_via"][e, k]

        def velocities(rows):
            """The impact onto ``rows``: whether it pushes and leaves the rest
            separating, the link angles and rates after it (relabelled), the impulses."""
            ad1, impulse, rates = impact(M, E, ad, rows)
            ad1 = jnp.where(hit, ad1, ad)
            pushes = jnp.all(jnp.where(r["cand_push"][e, k] & rows, impulse, 0.0) >= -tol)
            leaves = jnp.all(jnp.where(r["cand_check"][e, k], rates[row_of], 0.0) >= -tol)
            a2, ad2 = jnp.where(swap, a[perm], a), jnp.where(swap, ad1[perm], ad1)
            return pushes & leaves, a2, ad2, impulse

        rows = r["cand_rows"][e, k]
        moved, a2, ad2, impulse = velocities(rows)
        # the same contacts without friction: where only they could take the impact,
        # the contacts would slide through it
        slide = hit & (target >= 0) & velocities(rows & ~x_rows)[0]
        return moved, slide, m2, via, state(m2, a2, ad2), state(via, a2, ad2), hit & _slips(unilateral, rows, impulse, p)

    C = r["cand"].shape[1]
    moved, slides, ms, vias, xs, xvs, slips = jax.vmap(one)(jnp.arange(C))
    # each candidate's entry and, where its impact held more, the impact's mode's: one
    # closed loop for all, in turn (lax.map: the flow's own program of the closed loop,
    # not a batched copy of it)
    edges, qdd = jax.lax.map(lambda a_: modes.arrive(a_[0], t, a_[1], p),
                             (jnp.concatenate([ms, vias]), jnp.concatenate([xs, xvs])))

    def settle(k):
        """Whether candidate ``k`` is consistent at its entry (see the module docstring)."""
        r2 = modes.row(ms[k])
        forces_ok = jnp.all(jnp.where(r2["constraint_active"], edges[k], 0.0) >= -tol)
        # a constraint the impact held and the candidate lets go: held, its force
        # would pull (in the impact's mode); let go, its gap opens (in the candidate)
        gone = r["cand_release"][e, k]
        pulls = jnp.all(jnp.where(gone, edges[C + k], 0.0) <= tol)
        q2, qd2 = xs[k][:n], xs[k][n:]
        gap = lambda q: unilateral.gaps(chain, angles_of(r2["angles"], q, chain.fixed), r2["root"], p)  # noqa: E731
        acc = jax.jvp(lambda q: jax.jvp(gap, (q,), (qd2,))[1], (q2,), (qd2,))[1] + jax.jvp(gap, (q2,), (qdd[k],))[1]
        opens = jnp.all(jnp.where(gone, acc, 0.0) >= -tol)
        hit = r["cand_impact"][e, k]
        return (r["cand"][e, k] >= 0) & jnp.where(hit, moved[k] & pulls & opens, True) & forces_ok

    sticks = jax.vmap(settle)(jnp.arange(C))
    count = jnp.sum(sticks)
    k = jnp.argmax(sticks)
    code = r["edge_code"][e]
    status = jnp.where(count > 1, CODE["ambiguous"], jnp.where(slips[k], CODE["slip"], OK))
    status = jnp.where(count == 0, jnp.where(jnp.any(slides), CODE["slip"], CODE["inconsistent"]), status)
    status = jnp.where(code != OK, code, status)
    return jnp.where(status == OK, ms[k], d), jnp.where(status == OK, xs[k], x), status


def _slips(unilateral: Unilateral, rows, impulse, p):
    """Whether a sticking impulse onto ``rows`` needs more friction than ``p.mu`` at a
    foot (its tangential impulse against its normal impulse)."""
    out = jnp.zeros((), bool)
    feet = dict.fromkeys(f for _, f in unilateral.points)
    for foot in feet:
        tx = ty = jnp.zeros(())
        for i, (n, ax) in enumerate(unilateral.rows()):
            if ax is not None and dict(unilateral.points)[n] == foot:
                v = jnp.where(rows[i], impulse[i], 0.0)
                tx, ty = (tx + v, ty) if ax == 0 else (tx, ty + v)
        out = out | (jnp.abs(tx) > p.mu * ty + 1e-12)
    return out
