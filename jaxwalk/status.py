"""Named outcomes of a domain, a step, a walk; of a state's K steps (basins); of a
lane's Newton (search).

An outcome is an ``int`` code (an array, so it batches) into an :class:`Outcomes`
enumeration, which gives each code its name (what summaries print) and message
(what it means). ``ok`` is the only success of a step.
"""


class Outcomes:
    """An enumeration of named outcomes with messages (final).

    **Arguments:** ``pairs``: ``(name, message)`` in code order.

    ``names[c]`` / ``name(c)`` is the name of code ``c``, ``code[name]`` its code,
    ``message(c or name)`` its meaning; ``of(other, c)`` maps a code of another
    enumeration to this one's code of the same name.
    """

    def __init__(self, *pairs: tuple[str, str]):
        self.names = tuple(n for n, _ in pairs)
        self.messages = dict(pairs)
        self.code = {n: i for i, n in enumerate(self.names)}

    def __len__(self) -> int:
        return len(self.names)

    def name(self, code) -> str:
        return self.names[int(code)]

    def message(self, code_or_name) -> str:
        n = code_or_name if isinstance(code_or_name, str) else self.name(code_or_name)
        return self.messages[n]

    def of(self, other: "Outcomes", code) -> int:
        return self.code[other.name(code)]

    def table(self, other: "Outcomes"):
        """``t`` with ``t[c] = self.of(other, c)`` for every code ``c`` of ``other``
        whose name is one of ``self``'s (else -1): maps arrays of codes at once."""
        import numpy as np

        return np.array([self.code.get(n, -1) for n in other.names])


STEP = Outcomes(
    ("ok", "reached the nominal guard"),
    ("fall", "the hip went below its limit"),
    ("scuff", "a free foot point went below the ground"),
    ("contact_pull", "a pinned contact would have to pull (normal force < 0)"),
    ("slip", "a contact would slide: its friction ratio exceeded mu (when enforced), or an impact has no "
             "sticking answer but a sliding one (contacts = unilateral)"),
    ("tip", "the centre of pressure left the foot (when enforced)"),
    ("hyperextension", "a knee bent backwards"),
    ("guard_order", "the domain's exit guard was already past on entry"),
    ("time_limit", "the domain ran past its time limit"),
    ("solver_failed", "the ODE solver, or the root find of a guard crossing, failed"),
    ("nonfinite", "a NaN or inf appeared"),
    # unilateral contacts (jaxwalk.hybrid.contacts); last, so that every earlier code
    # keeps the number committed results hold it by
    ("zeno", "the step made more transitions than its table allows (max_visits) without reaching the section"),
    ("undeclared", "the contacts reached a set the model does not declare (a release or touchdown it has no mode for)"),
    ("inconsistent", "no declared contact set satisfies complementarity after a release or touchdown"),
    ("ambiguous", "two declared contact sets satisfy complementarity after a release or touchdown"),
)
_FAILURES = tuple((n, STEP.messages[n]) for n in STEP.names[1:])

# How a state's K steps end (jaxwalk.batch: basins).
BASIN = Outcomes(
    ("converged", "walked the K steps and ended within tol of the gait"),
    ("not_converged", "walked the K steps but ended elsewhere (another gait, a slow transient, a period-k orbit)"),
    *_FAILURES,
)

# How a lane of the batched Newton (jaxwalk.analysis.find_gaits) ends: a gait, or why not.
NEWTON = Outcomes(
    ("converged", "the step from the last iterate is ok and |P(z) - z| <= tol"),
    ("not_converged", "Newton stopped (its step criterion or max_iter) with |P(z) - z| > tol"),
    ("singular", "dP/dz - I was singular at an iterate"),
    ("diverged", "an iterate's step ended ok with a non-finite P(z) or dP/dz"),
    *_FAILURES,
    ("sequence_changed", "Newton's last step crossed a change of the step's mode sequence (dP/dz jumps there)"),
)

# The names used across the package (codes of STEP).
STATUSES, CODE = STEP.names, STEP.code
OK = CODE["ok"]


def name(code) -> str:
    """Status name of an integer step code."""
    return STEP.name(code)
