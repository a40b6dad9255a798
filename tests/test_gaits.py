"""Periodic gaits of the zoo: found by the CLI, stable, and as the literature and
the symmetry of eq. 11 say."""

import json

import jax.numpy as jnp
import numpy as np
import pytest
from conftest import gait

from jaxwalk.analysis import eigenvalues
from jaxwalk.cli import main
from jaxwalk.models import simplest


@pytest.mark.parametrize("name", ["compass", "kneed", "simplest"])
def test_cli_fixedpoint_finds_a_stable_passive_gait(name, tmp_path):
    assert main(["fixedpoint", f"configs/{name}.toml", "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    for key in ("coordinates", "state", "residual", "period", "step_length", "eigenvalues", "status"):
        assert key in s
    assert s["status"] == "converged"
    assert s["residual"] < 1e-10
    assert len(s["state"]) == len(s["coordinates"]) == len(s["eigenvalues"])
    assert max(np.hypot(*np.array(s["eigenvalues"]).T)) < 1.0
    assert s["period"] > 0 and s["step_length"] > 0
    for f in ("angles.png", "stick.png", "eigenvalues.png"):
        assert (tmp_path / f).stat().st_size > 1000
    assert not (tmp_path / "ground.png").exists()  # no feasibility margins: no ground figure


def test_simplest_walker_matches_garcias_published_gait():
    """Garcia's own code for the ASME 1998 paper (gamma = 0.009, long-period gait,
    'to 1e-10'): post-heel-strike theta = 0.20031090049483,
    thetadot = -0.19983247291764; eigenvalues -0.19120868949940 +/- 0.55633363687106i.
    Our section is pre-impact; map it through the heel-strike reset to compare."""
    _, p, g = gait("simplest")
    post = simplest.STANCE.reset(simplest.MODEL.section.embed(g.z, p), p)
    np.testing.assert_allclose(post[0], 0.20031090049483, atol=1e-9)
    np.testing.assert_allclose(post[1], 2 * 0.20031090049483, atol=1e-9)
    np.testing.assert_allclose(post[2], -0.19983247291764, atol=1e-9)
    lead = eigenvalues(g.jacobian)[0]
    # Our Jacobian is exact to ~1e-7 (see test_stepmap); Garcia's eigenvalues came
    # from finite differences in his code, and differ from ours by 1.1e-3 in
    # the real part and 1.4e-3 in magnitude: we allow 2e-3.
    assert abs(abs(lead) - abs(-0.19120868949940 + 0.55633363687106j)) < 2e-3
    assert abs(lead.real + 0.1912) < 2e-3 and abs(abs(lead.imag) - 0.5563) < 2e-3


@pytest.mark.parametrize("name,slope", [("compass", 0.05235987755982988), ("kneed", 0.05)])
def test_flat_ground_controlled_symmetries_gait_is_the_sloped_gait_rotated(name, slope):
    """Eq. 11's group action: the flat-ground gait under gamma = slope is the
    passive sloped gait with every angle shifted by -slope, velocities equal."""
    m, p, sloped = gait(name)
    shift = jnp.zeros_like(sloped.z).at[0].set(slope)
    guess = tuple(float(v) for v in sloped.z - shift + 0.01)  # near, not on, it
    _, _, flat = gait(name, start=guess, slope=0.0, gamma=slope)
    assert float(sloped.residual) < 1e-10 and float(flat.residual) < 1e-10
    np.testing.assert_allclose(flat.z, sloped.z - shift, atol=1e-9)
    np.testing.assert_allclose(np.sort(np.abs(eigenvalues(flat.jacobian))),
                               np.sort(np.abs(eigenvalues(sloped.jacobian))), atol=1e-7)


def test_host_newton_takes_optimistix_newtons_iterates():
    """find_gait's Newton (from the host, on the one compiled (dP/dz, P) program)
    is optimistix.Newton with the same tolerances and stopping rule: from the same
    guess it ends at the same fixed point, to rounding, after the same number of
    iterations (the design's differentiable fixed_point still runs optimistix)."""
    import jax

    from jaxwalk.analysis.fixedpoint import newton
    from jaxwalk.analysis.sensitivity import fixed_point

    m, p, tight = gait("compass")
    z0 = tight.z + jnp.array([2e-3, -1e-2, 1e-2])
    from conftest import TIGHT

    z, iters, _ = newton(m.MODEL, z0, p, TIGHT, tol=1e-10)
    z_optx, n_optx = jax.jit(lambda z0: fixed_point(m.MODEL, z0, p, TIGHT, 1e-10))(z0)
    assert int(iters) == int(n_optx) and 2 <= int(iters) < 40
    assert float(jnp.max(jnp.abs(z - z_optx))) < 1e-12


def test_host_newton_stops_at_the_step_maps_rounding_floor(monkeypatch):
    """Where P(z) carries rounding noise above tol / 100 (the biped at rtol 1e-10:
    1e-11 to 1e-9 as the adaptive step sequence changes), the Cauchy rule never holds
    and Newton used to wander to max_iter, ending converged or not by chance. It
    stops at the first iterate within tol whose residual is not below half the last
    one. The map here is linear, contraction 0.5, plus a deterministic 3e-11
    noise of z; tol 1e-10."""
    import jaxwalk.analysis.fixedpoint as fp

    z_star = np.array([0.1, -0.2, 0.3])
    A = np.diag([0.5, -0.3, 0.2])

    def noisy(model, z, p, solver):
        z = np.asarray(z)
        noise = 3e-11 * np.sin(1e12 * z)  # changes completely between iterates
        return jnp.asarray(A), jnp.asarray(z_star + A @ (z - z_star) + noise), _Ok()

    class _Ok:
        status = jnp.asarray(0)

    monkeypatch.setattr(fp, "linearise", noisy)
    seen = []
    z, iters, (J, z1, _) = fp.newton(None, z_star + 0.1, None, None, tol=1e-10, max_iter=40,
                                     callback=lambda k, r, s: seen.append(r))
    residual = float(np.max(np.abs(np.asarray(z1) - np.asarray(z))))
    assert residual <= 1e-10 and int(iters) < 6, seen
    assert float(np.max(np.abs(np.asarray(z) - z_star))) < 1e-10
    assert seen[-1] >= 0.5 * seen[-2]  # it stopped because the residual stopped falling
    assert fp.at_floor(5e-11, 6e-11, 1e-10) and not fp.at_floor(1e-11, 6e-11, 1e-10)
    assert not fp.at_floor(2e-10, 2e-10, 1e-10)  # never above tol
