"""The names of a model's gait quantities, with what each means: what
:func:`jaxwalk.analysis.quantities` computes, what ``[optimize]`` and
``jaxwalk search`` name, and what :func:`jaxwalk.models.schema` records. Plain
data of a model, below both the model registry and the analyses (it imports
nothing of jaxwalk's)."""

GENERIC = {
    "spectral_radius": "largest |eigenvalue| of the linearised step map",
    "period": "step period [s]",
    "step_length": "distance between successive stance contacts [m]",
    "speed": "step_length / period [m/s]",
    "cost_of_transport": "int sum_j |u_j w_j| dt / (m g step_length) over one step",
    "basin_radius": "radius (in the optimize.basin_scale units of jaxwalk basin's survival radii) of the "
                    "largest perturbation ball that a Lyapunov function of the linearised step map proves "
                    "safe from every failure margin (jaxwalk.analysis.lyapunov; 0 if unstable)",
}
# quantities of dP/dz: their derivative in the parameters is second order
SECOND_ORDER = ("spectral_radius", "basin_radius")


def known_quantities(model) -> dict[str, str]:
    """``{name: description}`` of every quantity :func:`jaxwalk.analysis.quantities` can
    give for ``model`` (a :class:`jaxwalk.hybrid.HybridModel`)."""
    out = dict(GENERIC)
    for d in model.domain_names:
        out[f"duration_{d}"] = f"time in mode {d} [s] (visited more than once in a step: the sum)"
        out[f"share_{d}"] = f"fraction of the step in mode {d}"
    for name in failures(model):
        out[f"margin_{name}"] = f"least value of the failure function {name!r} inside the step's domains (> 0: away from it)"
    if model.measures is not None:
        out.update(dict(model.measures.docs))
    if model.weight is None:
        out.pop("cost_of_transport")
    return out


def failures(model) -> tuple[str, ...]:
    """The names of the model's failure functions, each once, in the order its mode
    table checks them."""
    return model.table.failures
