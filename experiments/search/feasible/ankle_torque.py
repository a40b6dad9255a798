"""Where the stance-ankle torque of paper_gamma008.toml's gait comes from, against
what its heel can hold (at most r_h F_y, 0.05 F_y here): per sample of tl, kl and hl,
the centre of pressure (m ahead of the heel), the stance normal force F_y, the
stance-ankle torque u and each law's share of it (spring-damper, (partial)
controlled symmetries, scuffing prevention; lz: lambda-zeroing's).

    python experiments/search/feasible/ankle_torque.py > experiments/search/feasible/ankle_torque.txt
"""

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np

from jaxwalk.config import load
from jaxwalk.hybrid.domain import split
from jaxwalk.models import knees_feet as kf
from jaxwalk.simulate import step

cfg = load("configs/paper_gamma008.toml")
p = cfg.params
_, info = jax.jit(lambda z: step(cfg.model, z, p, cfg.solver))(jnp.asarray(cfg.initial))
for dom in ("tl", "kl", "hl"):
    i, d = kf.ORDER.index(dom), kf.DOMAINS[dom]
    t0, x0, dur = info.t_entry[i], info.x_entry[i], info.durations[i]
    entry = d.entry(t0, x0, p)
    ts = t0 + dur * jnp.linspace(0, 1, 9)
    sol = dfx.diffeqsolve(dfx.ODETerm(lambda t, x, a: d.vector_field(t, x, entry, p)), dfx.Tsit5(), t0, ts[-1],
                          None, x0, saveat=dfx.SaveAt(ts=ts), max_steps=100_000,
                          stepsize_controller=dfx.PIDController(rtol=1e-10, atol=1e-12))
    for t, x in zip(ts, sol.ys):
        q, qd = split(x)
        dyn = kf.MECHANICS[dom].at(q, qd, p)
        parts = [float(np.asarray(law(t, dyn, entry, p))[0]) for law in kf.CONTROLS[dom].laws]
        dyn_, u, qdd, lam = kf.solve(dom, t, x, entry, p)
        r = kf.reactions(dom, dyn_, qdd, lam, p)
        print(f"{dom} t-t0={float(t - t0):.3f} s  cop={float(r['cop'] - r['x_heel']):+.3f} m  "
              f"Fy={float(r['stance_force'][1]):5.2f} N  u={float(u[0]):+.3f} N m  "
              f"laws={[round(v, 3) for v in parts]}  lz={float(u[0]) - sum(parts):+.3f}")
