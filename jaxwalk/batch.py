"""Many section states through up to K steps at once: the step map batched.

A *lane* is one state's walk: ``(z (s,), status, k)``, its section state, its
status so far and the steps it has completed. :func:`advance` moves a fixed-size
batch of lanes (``vmap`` of the step map inside a ``lax.while_loop``) by up to
``rounds`` steps each; a lane that has failed or done its K steps is given a
failed prior status, so its step integrates nothing (``flow`` runs it with
``t1 = t0``) and keeps its state, and the loop ends early once no lane walks.

Under ``vmap`` a finished lane still shares the vector work of its batch, so
:func:`run_states` also refills: the states of a chunk form a pool, and each
call of :func:`advance` takes the next ``batch`` lanes that still walk (padded
with idle lanes, so every call has one shape and nothing recompiles). A fallen
lane therefore stops costing work after at most ``rounds`` steps. Each batch
is sharded over the local devices (``jax.jit`` with a ``NamedSharding`` on a 1-D
mesh). A lane's steps depend on that lane alone, so the results are bitwise the
same for any chunk size, batch size, ``rounds`` and device count, as long as
there are at least 2 lanes per device (:func:`check_batch`). A single unbatched
``jaxwalk.step`` is compiled with other fusions and agrees to a few ulps.

Outcomes (``OUTCOMES``, an ``int`` code per state):

- ``converged``: walked all K steps and ``|z_K - z*|_inf < tol`` (with
  ``stop_near``: came within ``tol`` of ``z*`` after some step ``k <= K``, and
  stopped there, ``survived = k``);
- ``not_converged``: walked all K steps but ended elsewhere (another gait, a
  slow transient, a period-k orbit);
- a failure name of :mod:`jaxwalk.status` (``fall``, ``scuff``, ``time_limit``,
  ``guard_order``, ..., ``solver_failed``, ``nonfinite``) at step ``failed_step``.

Choosing ``tol``: it is compared with the max-norm distance after K steps, so it
must lie well above the fixed point's own accuracy (Newton residual, solver
rtol ~1e-10) and well below the perturbations studied. A state at distance ``r``
inside the linear basin is at about ``r rho^K`` after K steps (``rho`` the
spectral radius of ``dP/dz``): pick K with ``r_max rho^K << tol``; states that
converge slower than that are reported ``not_converged``.

``stop_near`` saves the converging lanes' remaining steps (most of the work of
a basin whose gait contracts slowly, like the biped's, rho = 0.83): a lane
within ``tol`` of ``z*`` is inside the fixed point's linear neighbourhood (the
step map's quadratic terms there are ~tol^2), so it stays near and converges;
``tests/test_basin.py`` walks such lanes K more steps and checks it.
"""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec
from jaxtyping import Array

from .hybrid.graph import HybridModel
from .simulate import Solver, step
from .status import BASIN, CODE, OK, STEP

OUTCOMES, OUTCOME = BASIN.names, BASIN.code
_OF_STEP = BASIN.table(STEP)  # a step failure's code -> the basin outcome of that name
IDLE = CODE["nonfinite"]  # prior status given to lanes that must not move


def within(z, z_star, tol):
    """``|z - z*|_inf < tol`` per lane, ``(..., s) -> (...)`` (NumPy or JAX arrays)."""
    return abs(z - z_star).max(axis=-1) < tol


def advance(model: HybridModel, zs: Array, status: Array, done: Array, p, solver: Solver,
            steps: Array, rounds: Array, z_star: Array, stop_tol: Array):
    """Up to ``rounds`` more steps of each lane of ``zs (b, s)``, ``status (b,)``,
    ``done (b,)`` (steps completed), never past ``steps`` in all, and none once a
    lane has done a step and is within ``stop_tol`` of ``z_star (s,)`` (max-norm;
    ``stop_tol = 0``: never). Returns the new ``(zs, status, done)``."""
    one = jax.vmap(lambda z, st: step(model, z, p, solver, prior=st))

    def walking(z, st, k):
        return (st == OK) & (k < steps) & ~((k > 0) & within(z, z_star, stop_tol))

    def cond(carry):
        j, z, st, k = carry
        return (j < rounds) & jnp.any(walking(z, st, k))

    def body(carry):
        j, z, st, k = carry
        active = walking(z, st, k)
        z1, info = one(z, jnp.where(active, st, IDLE))
        st = jnp.where(active, info.status, st)
        k = jnp.where(active & (info.status == OK), k + 1, k)
        return j + 1, jnp.where(active[:, None], z1, z), st, k

    _, zs, status, done = jax.lax.while_loop(cond, body, (jnp.asarray(0), zs, status, done))
    return zs, status, done


class Result(eqx.Module):
    """Per state (leading axis ``n``): ``outcome`` (code into ``OUTCOMES``),
    ``survived`` (steps completed ``ok``: ``K`` if it walked them all, fewer if it
    failed or, with ``stop_near``, converged),
    ``failed_step`` (1-based step that failed, ``-1`` if none), ``z`` ``(n, s)``
    (the last state reached on the section)."""

    outcome: Array
    survived: Array
    failed_step: Array
    z: Array


def outcomes_of(z, status, done, z_star, tol) -> Result:
    """Outcomes of finished lanes (NumPy: exact, no compile)."""
    near = within(z, np.asarray(z_star), tol)
    ok = status == OK
    outcome = np.where(ok, np.where(near, OUTCOME["converged"], OUTCOME["not_converged"]), _OF_STEP[status])
    return Result(outcome.astype(np.int8), done.astype(np.int32),
                  np.where(ok, -1, done + 1).astype(np.int32), z)


def mesh(devices=None) -> Mesh:
    """A 1-D mesh (axis ``"lanes"``) over ``devices`` (default: all local ones)."""
    return Mesh(np.asarray(devices if devices is not None else jax.local_devices()), ("lanes",))


@functools.cache
def batch_runner(model: HybridModel, solver: Solver, devices: tuple):
    """``(f, sharding)``: ``f(zs, status, done, p, steps, rounds)`` is
    :func:`advance` jitted with the lanes sharded over ``devices`` (a
    ``NamedSharding`` on a 1-D mesh; one compile per batch shape)."""
    lanes = NamedSharding(mesh(devices), PartitionSpec("lanes"))

    def f(zs, status, done, p, steps, rounds, z_star, stop_tol):
        return advance(model, zs, status, done, p, solver, steps, rounds, z_star, stop_tol)

    return jax.jit(f, in_shardings=(lanes, lanes, lanes) + (None,) * 5, out_shardings=lanes), lanes


def check_batch(batch: int, n_devices: int):
    """``batch`` must split into at least 2 lanes per device: XLA compiles a batch
    of one lane differently (fusions, FMA contraction), which changes last bits."""
    if batch % n_devices or batch < 2 * n_devices:
        raise ValueError(f"must be a multiple of the device count ({n_devices}) and at least "
                         f"2 per device, got {batch}")


def run_states(model: HybridModel, zs, p, solver: Solver, steps: int, z_star, tol: float,
               batch: int = 128, rounds: int = 4, devices=None, stop_near: bool = False) -> Result:
    """``zs (n, s)`` through up to ``steps`` steps as one pool of lanes: each call
    advances the first ``batch`` lanes still walking by ``rounds`` steps
    (``stop_near``: a lane within ``tol`` of ``z_star`` after a step stops)."""
    devices = tuple(devices if devices is not None else jax.local_devices())
    check_batch(batch, len(devices))
    f, sharding = batch_runner(model, solver, devices)
    z_star = np.asarray(z_star, float)
    n = len(zs)
    z = np.concatenate([np.asarray(zs, float), z_star[None]])  # row n: an idle lane for padding
    st = np.where(np.arange(n + 1) < n, OK, IDLE).astype(np.int64)
    st[:n] = np.where(np.all(np.isfinite(z[:n]), axis=1), OK, CODE["nonfinite"])
    k = np.zeros(n + 1, np.int64)
    put = lambda a: jax.device_put(a, sharding)
    stop_tol = tol if stop_near else 0.0
    args = (p, jnp.asarray(steps), jnp.asarray(rounds), jnp.asarray(z_star), jnp.asarray(stop_tol))
    while True:
        stopped = (k[:n] > 0) & within(z[:n], z_star, stop_tol)
        live = np.flatnonzero((st[:n] == OK) & (k[:n] < steps) & ~stopped)[:batch]
        if live.size == 0:
            break
        idx = np.concatenate([live, np.full(batch - live.size, n)])
        z1, st1, k1 = f(put(z[idx]), put(st[idx]), put(k[idx]), *args)
        z[live], st[live], k[live] = (np.asarray(a)[: live.size] for a in (z1, st1, k1))
    return outcomes_of(z[:n], st[:n], k[:n], z_star, tol)


def run_chunks(model: HybridModel, zs, p, solver: Solver, steps: int, z_star, tol: float,
               chunk: int = 1024, batch: int = 128, rounds: int = 4, devices=None, which=None,
               stop_near: bool = False):
    """Yield ``(i, Result)`` for chunk ``i`` of ``zs (N, s)`` (``chunk`` states, the
    last one shorter), each run by :func:`run_states`, for ``i`` in ``which``
    (default: all, in order)."""
    n_chunks = -(-len(zs) // chunk)
    for i in range(n_chunks) if which is None else which:
        part = np.asarray(zs)[i * chunk: (i + 1) * chunk]
        yield i, run_states(model, part, p, solver, steps, z_star, tol, batch, rounds, devices, stop_near)


def run_batch(model: HybridModel, zs, p, solver: Solver, steps: int, z_star, tol: float,
              chunk: int = 1024, batch: int = 128, rounds: int = 4, devices=None,
              stop_near: bool = False) -> Result:
    """All of ``zs (N, s)`` through up to ``steps`` steps: a ``Result`` of ``N``
    lanes (see :func:`run_chunks`)."""
    parts = [r for _, r in run_chunks(model, zs, p, solver, steps, z_star, tol, chunk, batch, rounds,
                                      devices, stop_near=stop_near)]
    return jax.tree.map(lambda *a: np.concatenate(a), *parts)
