"""Pin this process to one CPU core unless ``--cores all`` is given; import it
before JAX creates its thread pool (see README.md, "One core")."""

import os
import sys


def pin(argv=None) -> None:
    a = " ".join(sys.argv[1:] if argv is None else argv).replace("=", " ").split()
    if not any(x == "--cores" and y == "all" for x, y in zip(a, a[1:])):
        try:
            os.sched_setaffinity(0, {max(os.sched_getaffinity(0))})
        except (AttributeError, OSError):  # not Linux
            pass
