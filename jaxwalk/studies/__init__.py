"""The commands, one study each: ``job(args) -> Job``, ``run(job, out) -> result``,
``report(job, result, out) -> line``.

- ``job`` checks the command's inputs (its arguments, the config, the command's
  own table) with the kit of :mod:`jaxwalk.config`: a bad input is one
  ``ConfigError`` line, raised before JAX is imported or anything is written;
- ``run`` does all the numerics (figures' samples included); the only files it
  writes are what lets it resume: ``out/chunks`` (:class:`jaxwalk.store.Store`)
  and, as they grow, continue's summary so far and optimize's ``history.jsonl``;
- ``report`` writes ``summary.json`` (:func:`jaxwalk.store.write_json`) and the
  figures (:mod:`jaxwalk.plots`), and returns the line the command prints.

:mod:`jaxwalk.cli` is the table of these modules plus argument parsing. A study
module imports JAX inside ``run`` and ``report`` only, so ``job`` stays fast.
"""

import time
from dataclasses import dataclass
from pathlib import Path

STARTED = time.time()  # the command's start (jaxwalk.cli.main resets it)


def finished(summary: dict) -> dict:
    """``summary`` with ``wall_time_s`` the whole command's so far (imports included)."""
    return {**summary, "wall_time_s": time.time() - STARTED}


def clear(out: Path, *names):
    """Remove figures a previous run left in ``out`` that this run does not draw."""
    for n in names:
        (Path(out) / n).unlink(missing_ok=True)


@dataclass(frozen=True)
class Chunked:
    """The job of a study run in resumable chunks (basin, search): the config, its
    table's spec, ``--part K/P`` as ``(K, P)``, ``--max-chunks`` and how to join
    several processes (:class:`jaxwalk.distributed.Cluster`, ``None``: alone)."""

    cfg: object  # jaxwalk.config.Config
    spec: object  # the study's Spec
    part: tuple[int, int] | None
    max_chunks: int | None
    cluster: object = None  # jaxwalk.distributed.Cluster


def chunked(args, spec_of) -> Chunked:
    """``Chunked`` of ``args``: the arguments checked first, then the config and
    ``spec_of(cfg)`` (its table)."""
    from ..config import load
    from ..distributed import of_args

    p, cluster = part(args), of_args(args)
    cfg = load(args.config, tuple(args.set))
    return Chunked(cfg, spec_of(cfg), p, args.max_chunks, cluster)


def share(job: Chunked) -> tuple[int, int]:
    """``(K, P)``: this run's share of the chunks, those ``i`` with ``i mod P = K``.
    Of ``--part``; else of the ``jax.distributed`` job (joined here if the flags ask,
    before JAX starts its backend; ``(0, 1)`` alone)."""
    if job.part is not None:
        return job.part
    if job.cluster is not None:
        from ..distributed import join

        return join(job.cluster)
    import jax

    return jax.process_index(), jax.process_count()


def stopped(label: str, job: Chunked, out) -> str:
    """The line of a run that returned no result: a process of several that is done
    (process 0 writes), or chunks left to run."""
    from ..distributed import joined

    if job.part is None and joined():
        import jax

        return (f"{label}: process {jax.process_index()} of {jax.process_count()} is done; "
                f"process 0 writes the outputs -> {out}")
    return f"{label}: stopped with chunks left; run the same command again to resume -> {out}"


def part(args) -> tuple[int, int] | None:
    """``(K, P)`` of ``--part K/P`` (None without it); checks ``--max-chunks``."""
    from ..config import ConfigError, number

    if args.max_chunks is not None:
        number("--max-chunks", args.max_chunks, "int", 1, None, open_lo=False)
    if args.part is None:
        return None
    k, _, n = args.part.partition("/")
    if not (k.isdigit() and n.isdigit() and int(k) < int(n)):
        raise ConfigError(f"--part: expected K/P with 0 <= K < P (e.g. 0/2), got {args.part!r}")
    return int(k), int(n)
