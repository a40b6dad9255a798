"""The ``[optimize]`` table of a config, checked without JAX: the tuned box, the
objective's terms, the bounds, the optimiser (:func:`problem`). The numerics of
the design (box coordinates, the objective and its gradient) are
:mod:`jaxwalk.design`.
"""

from dataclasses import dataclass

from .config import ConfigError, choice, keys_of, number

KINDS = ("value", "target", "below", "above")
# the keys of each table this module checks (docs/configs.md documents them all)
TABLES = {"optimize": ("tune", "objective", "require", "optimizer", "learning_rate", "schedule", "iterations",
                       "max_halvings", "accept_tol", "samples", "spectral_derivative", "until", "basin_scale",
                       "basin_margins"),
          "optimize.objective": ("quantity", "weight", "kind", "target")}
SCHEDULES = ("constant", "cosine", "exponential")
# optax's first-order optimisers, each called as optax.<name>(learning_rate=schedule)
# (a test checks they are; second-order ones such as lbfgs need the loss in update).
OPTIMISERS = ("adabelief", "adadelta", "adafactor", "adagrad", "adam", "adamax", "adamaxw", "adamw", "amsgrad",
              "fromage", "lamb", "lars", "lion", "nadam", "nadamw", "noisy_sgd", "novograd",
              "optimistic_gradient_descent", "radam", "rmsprop", "sgd", "sign_sgd", "sm3", "yogi")


def quantity_docs(cfg) -> dict:
    """``{quantity: description}`` a gait of ``cfg``'s model (with its options) has
    (:func:`jaxwalk.analysis.sensitivity.known_quantities`, read from the schema)."""
    from .models import options_key

    return cfg.schema["quantities"][options_key(cfg.raw["options"], cfg.schema["options"])]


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
    basin_scale: tuple[float, ...] = ()  # (s,) basin_radius's perturbation units (empty: ones)
    basin_margins: tuple[str, ...] = ()  # the failure margins basin_radius counts (empty: all)


def _float(where, v, lo=None, hi=None) -> float:
    return float(number(where, v, lo=lo, hi=hi, open_lo=False))


def problem(cfg) -> Problem:
    """Validate ``cfg.raw["optimize"]`` against the model (one-line errors)."""
    raw = cfg.raw.get("optimize")
    if not isinstance(raw, dict):
        raise ConfigError("optimize: the config has no [optimize] table")
    keys_of("optimize", raw, TABLES["optimize"])
    sp = cfg.schema["params"]
    known = {**quantity_docs(cfg), **{k: "the parameter itself" for k in raw.get("tune", {}) or {}}}
    tune = raw.get("tune")
    if not isinstance(tune, dict) or not tune:
        raise ConfigError("optimize.tune: expected a table {param = [lo, hi], ...} with at least one entry")
    lo, hi = [], []
    for k, b in tune.items():
        if k not in sp or not sp[k].get("tunable", True):
            raise ConfigError(f"optimize.tune.{k}: not a tunable parameter of {cfg.model_name}")
        if not isinstance(b, list) or len(b) != 2:
            raise ConfigError(f"optimize.tune.{k}: expected [lo, hi]")
        a, c = (_float(f"optimize.tune.{k}", v) for v in b)
        s = sp[k]
        if not a <= c or (s["lo"] is not None and a < s["lo"]) or (s["hi"] is not None and c > s["hi"]):
            raise ConfigError(f"optimize.tune.{k}: need lo <= hi (lo = hi: frozen) inside the parameter's own bounds "
                              f"[{s['lo']}, {s['hi']}], got [{a}, {c}]")
        if not a <= cfg.raw["params"][k] <= c:
            raise ConfigError(f"optimize.tune.{k}: the start value {cfg.raw['params'][k]} is outside [{a}, {c}]")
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
        keys_of(w, t, TABLES["optimize.objective"])
        kind = choice(f"{w}.kind", t.get("kind", "value"), KINDS)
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
    if opt not in OPTIMISERS:
        raise ConfigError(f"optimize.optimizer: not an optax optimiser jaxwalk runs: {opt!r} (one of {', '.join(OPTIMISERS)})")
    sched = choice("optimize.schedule", raw.get("schedule", "constant"), SCHEDULES)

    def _int(k, d, lo, hi):
        return number(f"optimize.{k}", raw.get(k, d), "int", lo, hi, open_lo=False)

    return Problem(
        tuple(tune), tuple(lo), tuple(hi), tuple(terms), _bounds("require"), opt,
        _float("optimize.learning_rate", raw.get("learning_rate", 0.02), 0.0, 10.0), sched,
        _int("iterations", 50, 0, 100_000), _int("max_halvings", 5, 0, 30),
        _float("optimize.accept_tol", raw.get("accept_tol", 1e-9), 0.0, 1.0), _int("samples", 41, 3, 10_000),
        choice("optimize.spectral_derivative", raw.get("spectral_derivative", "exact"), ("exact", "central")),
        _bounds("until"), _scale(raw.get("basin_scale", {}), cfg.schema["section"]),
        _margins(raw.get("basin_margins", []), [k[len("margin_"):] for k in known if k.startswith("margin_")]),
    )


def _margins(v, names) -> tuple[str, ...]:
    """``optimize.basin_margins = ["hyperextension", ...]``: failure names (default: all)."""
    if not isinstance(v, list) or any(k not in names for k in v):
        raise ConfigError(f"optimize.basin_margins: expected a list of the model's failures ({', '.join(names)}), got {v!r}")
    return tuple(v)


def _scale(t, names) -> tuple[float, ...]:
    """``optimize.basin_scale = {coordinate = unit}`` (default 1 each), as
    ``basin.survival.scale``: ``basin_radius`` counts perturbations in these units."""
    if not isinstance(t, dict):
        raise ConfigError(f"optimize.basin_scale: expected a table {{section coordinate = unit}}, got {t!r}")
    keys_of("optimize.basin_scale", t, names)
    return tuple(float(number(f"optimize.basin_scale.{n}", t.get(n, 1.0), lo=0.0)) for n in names) if t else ()


