"""Named outcomes of a domain, a step, a walk.

Every run ends in one of these codes (an ``int`` array, so it batches); the name
is what summaries print. ``ok`` is the only success.
"""

STATUSES = (
    "ok",  # reached the nominal guard
    "fall",  # hip below its limit
    "scuff",  # a free foot point went below the ground
    "contact_pull",  # a pinned contact would have to pull (normal force < 0)
    "slip",  # friction ratio above the friction coefficient (when enforced)
    "tip",  # centre of pressure outside the foot (when enforced)
    "hyperextension",  # a knee bent backwards
    "guard_order",  # the domain's exit guard was already past on entry
    "time_limit",  # the domain ran past its time limit
    "solver_failed",  # the ODE solver, or the root find of a guard crossing, failed
    "nonfinite",  # a NaN or inf appeared
)
CODE = {name: i for i, name in enumerate(STATUSES)}
OK = CODE["ok"]


def name(code) -> str:
    """Status name of an integer code."""
    return STATUSES[int(code)]

# How a lane of the batched Newton (jaxwalk.analysis.find_gaits) ends: a gait, or why not.
NEWTON_OUTCOMES = ("converged", "not_converged", "singular", "diverged") + STATUSES[1:]
NEWTON_OUTCOME = {n: i for i, n in enumerate(NEWTON_OUTCOMES)}
