"""``jaxwalk simulate | fixedpoint | continue | reproduce | optimize | basin | search | params``.

Each command but ``params`` is a study (:mod:`jaxwalk.studies`): ``job(args)``
checks the input, ``run(job, out)`` computes, ``report(job, result, out)`` writes
and says what it found. This module is the table of them and argument parsing.

A bad input (arguments, config, ``--set``, ``--out``) prints one line and exits 2,
before JAX is imported or anything is written. A walker with no gait is an answer
(exit 0, its status in ``summary.json``), not an error. Interrupted (Ctrl-C, SIGTERM):
one line, exit 130 / 143; basin, search, optimize and reproduce resume when rerun.
basin and search also run as several processes (:mod:`jaxwalk.distributed`); one
that stops on an error leaves at once, so that the others do not wait for it.
"""

import argparse
import importlib
import os
import signal
import sys
import time
import traceback
from pathlib import Path

from .distributed import Unreachable, joined, leave
from .errors import ConfigError

# command -> (its study in jaxwalk.studies, what it does)
COMMANDS = {
    "simulate": ("walk", "walk some steps from the config's initial state"),
    "fixedpoint": ("gait", "Newton for a periodic gait; its eigenvalues"),
    "continue": ("branch", "continue the gait in one parameter; bifurcation picture"),
    "reproduce": ("reproduce", "the paper's biped beside the paper: figures and REPRODUCTION.md"),
    "optimize": ("design", "tune gains and physical constants with optax ([optimize] table)"),
    "basin": ("basin", "basins of attraction: 2-D slices, survival curve ([basin] table)"),
    "search": ("search", "batched Newton over a box of parameters: where gaits exist, are stable, "
                         "and their families ([search] table)"),
}
RESUMABLE = ("basin", "search", "optimize", "reproduce")
ABOUT = """Simulate hybrid bipedal walkers, find their gaits, map basins, tune parameters.

A bad input prints one line and exits 2 before anything is written. A walker
with no gait is an answer (exit 0, its status in summary.json). Interrupted:
one line, exit 130 (Ctrl-C) or 143 (SIGTERM); basin, search, optimize and
reproduce resume when the same command is run again."""


def out_dir(args, command) -> Path:
    """The output folder of ``args.out`` (default ``out/<config>/<command>``), created;
    ``ConfigError`` (``--out: ...``) if it cannot be. Called once the input is
    checked and before any work, so it also turns the compilation cache on."""
    out = Path(args.out) if args.out else Path("out") / Path(args.config).stem / command
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {str(out)!r}: exists and is not a folder")
    above = out
    while not above.exists() and above != above.parent:
        above = above.parent
    if not above.is_dir():
        raise ConfigError(f"--out {str(out)!r}: {str(above)!r} is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".jaxwalk-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise ConfigError(f"--out {str(out)!r}: cannot write there ({e.strerror or e})") from None
    compilation_cache()
    return out


def study(args) -> int:
    """Run the study of ``args.command``: check, compute, report (one line printed)."""
    module = importlib.import_module(f".studies.{COMMANDS[args.command][0]}", __package__)
    job = module.job(args)
    out = out_dir(args, args.command)
    result = module.run(job, out)
    print(module.report(job, result, out))
    return 0


def cmd_params(args) -> int:
    from . import models

    try:
        spec = models.schema(args.model)["params"]
    except ValueError as e:
        raise ConfigError(f"model: {e}") from None
    print(f"{'name':14s} {'default':<12s} {'range':<24s} description")
    for n, s in spec.items():
        lo = "-inf" if s["lo"] is None else f"{s['lo']:g}"
        hi = "inf" if s["hi"] is None else f"{s['hi']:g}"
        rng = f"{'(' if s['open_lo'] else '['}{lo}, {hi}]"
        print(f"{n:14s} {s['default']:<12.6g} {rng:<24s} {s['doc']}")
    return 0


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line (and exit 2) like every other bad input."""

    def error(self, message):
        print(f"jaxwalk: error: {' '.join(message.split())} (see: {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="jaxwalk", description=ABOUT, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="command", required=True)
    sp = {name: sub.add_parser(name, help=helptext) for name, (_, helptext) in COMMANDS.items()}
    for name, p in sp.items():
        p.add_argument("config", **({"nargs": "?", "default": "configs/paper_original.toml"} if name == "reproduce"
                                    else {"help": "TOML config (see configs/)"}))
        p.add_argument("--out", help=f"output folder (default out/<config>/{name})"
                                     + ("; rerun to resume" if name in RESUMABLE else ""))
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a config value, e.g. params.slope=0.05")
        p.set_defaults(fn=study)
    sp["simulate"].add_argument("--steps", type=int, help="number of steps (overrides simulate.steps)")
    c = sp["continue"]
    c.add_argument("--param", required=True, help="a params field, e.g. gamma or slope")
    c.add_argument("--from", dest="start", type=float, required=True)
    c.add_argument("--to", dest="stop", type=float, required=True)
    c.add_argument("--points", type=int, default=21, help="nominal number of points (default 21)")
    r = sp["reproduce"]
    r.add_argument("--gamma-to", type=float, default=0.04, help="end of the gamma branch (default 0.04)")
    r.add_argument("--points", type=int, default=9, help="nominal points on the branch (default 9)")
    r.add_argument("--steps", type=int, default=10, help="steps to walk from the initial condition")
    sp["optimize"].add_argument("--verify-steps", type=int, default=50,
                                help="steps walked when re-simulating the final gait from scratch (default 50; 0: none)")
    for name, what in (("basin", "split a run over independent jobs; the one that finds no chunk missing writes "
                                 "the outputs"),
                       ("search", "of each pass; rerun once every part is done to go on")):
        sp[name].add_argument("--max-chunks", type=int, help="stop after this many new chunks (resume later)")
        sp[name].add_argument("--part", metavar="K/P", help=f"run only the chunks i with i mod P = K ({what})")
        g = sp[name].add_argument_group("several processes (jax.distributed; docs/distributed.md)")
        g.add_argument("--distributed", action="store_true",
                       help="join a jax.distributed job, its cluster detected (SLURM, Open MPI): process K of P "
                            "runs the chunks i mod P = K, process 0 writes the outputs")
        g.add_argument("--coordinator", metavar="HOST:PORT",
                       help="the explicit form: process 0's address (it runs the coordinator there)")
        g.add_argument("--num-processes", type=int, metavar="P", help="with --coordinator: the number of processes")
        g.add_argument("--process-id", type=int, metavar="K", help="with --coordinator: this process, 0 to P-1")
        g.add_argument("--connect-timeout", type=float, metavar="S",
                       help="seconds to reach the coordinator and for every process to join (default 300)")
    p = sub.add_parser("params", help="list a model's parameters: default, allowed range, meaning and unit")
    p.add_argument("model")
    p.set_defaults(fn=cmd_params)
    for p in sub.choices.values():
        p.add_argument("--quiet", action="store_true", help="no progress on stderr (errors and warnings only)")
    return ap


def compilation_cache():
    """Keep every compiled program on disk, however fast it compiled (a run has
    a hundred small ones besides the step map): ``$JAXWALK_CACHE`` (default
    ``~/.cache/jaxwalk/xla``; empty: off); and the largest programs' executables
    with their traces in ``$JAXWALK_PROGRAMS`` (default: its ``programs`` folder;
    empty: off; :mod:`jaxwalk.executables`)."""
    import jax

    from . import executables

    path = os.environ.get("JAXWALK_CACHE", str(Path.home() / ".cache" / "jaxwalk" / "xla"))
    if path and not jax.config.jax_compilation_cache_dir:
        jax.config.update("jax_compilation_cache_dir", path)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
        programs = os.environ.get("JAXWALK_PROGRAMS", str(Path(path) / "programs"))
        executables.enable(programs or None)


def fewer_malloc_arenas() -> bool:
    """Two glibc malloc arenas instead of up to eight per core (``mallopt``, as
    ``MALLOC_ARENA_MAX=2`` would): XLA compiles on several threads, each with an
    arena of its own, which a big compile leaves fragmented and resident.
    ``jaxwalk optimize configs/optimize_robust.toml`` to its first iteration: peak
    RSS 4.55 -> 3.79 GiB in the same time; but many smaller compiles ran ~10 %
    slower (two test files, run in both orders: +10 %, +8 %), so only ``optimize`` asks for it
    (:func:`console`). A ``MALLOC_ARENA_MAX`` of the user's is kept; without glibc
    nothing changes. **Returns:** whether it was set."""
    if "MALLOC_ARENA_MAX" in os.environ or not sys.platform.startswith("linux"):
        return False
    import ctypes

    try:
        return ctypes.CDLL("libc.so.6").mallopt(-8, 2) == 1  # M_ARENA_MAX; 1 on success
    except (OSError, AttributeError):
        return False


ELEMENTAL = "--xla_cpu_use_fusion_emitters=false"


def elemental_emitter() -> bool:
    """Ask XLA's CPU compiler for its elemental emitter, not its fusion emitters
    (``ELEMENTAL`` added to ``XLA_FLAGS``; read when XLA's CPU backend starts). The
    same programs, emitted differently; answers move by rounding only. It does
    less work but on fewer threads: on one core a program compiles 1.6-2.5x faster
    in about half the memory, on two about as fast (docs/performance.md). Only
    ``optimize`` (:func:`console`: peak RSS 3.91 -> 3.13 GB, 325 -> 345 s to its
    first iteration) and the tests (one worker per core) ask for it. A setting of
    the user's own is kept, and only on jaxlib 0.10.2, where it was measured: XLA
    aborts on a flag it does not know. **Returns:** whether it was set."""
    from importlib.metadata import PackageNotFoundError, version

    flags = os.environ.get("XLA_FLAGS", "")
    try:
        ours = version("jaxlib") == "0.10.2"
    except PackageNotFoundError:
        ours = False
    if "xla_cpu_use_fusion_emitters" in flags or not ours:
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {ELEMENTAL}".strip()
    return True


class Interrupted(BaseException):
    """SIGTERM, raised where Python next runs (like Ctrl-C's KeyboardInterrupt)."""


def _terminate(signum, frame):
    raise Interrupted()


def main(argv=None) -> int:
    from . import studies

    studies.STARTED = time.time()
    args = parser().parse_args(argv)
    if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
        try:
            signal.signal(signal.SIGTERM, _terminate)
        except ValueError:  # not the main thread
            pass
    from . import progress

    progress.QUIET = args.quiet
    try:
        return leave(_answer(args))
    except BaseException:  # a bug: its traceback, and a process of several leaves at once
        if joined():
            traceback.print_exc()
            leave(1)
        raise


def _answer(args) -> int:
    """Run the command; an error it names is one line and an exit code."""
    try:
        return args.fn(args)
    except ConfigError as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        return 2
    except (KeyboardInterrupt, Interrupted) as e:
        again = "; rerun the same command to resume" if args.command in RESUMABLE else ""
        print(f"jaxwalk: interrupted{again}", file=sys.stderr)
        return 130 if isinstance(e, KeyboardInterrupt) else 143
    except Unreachable as e:
        print(f"jaxwalk: error: {e}", file=sys.stderr)
        return 1
    except OSError as e:
        where = f" {e.filename}" if getattr(e, "filename", None) else ""
        print(f"jaxwalk: error: cannot write{where}: {e.strerror or e}", file=sys.stderr)
        return 1


def console() -> int:
    """The ``jaxwalk`` executable: :func:`main`, with :func:`fewer_malloc_arenas`
    and :func:`elemental_emitter` for ``optimize`` (set before JAX starts)."""
    if sys.argv[1:2] == ["optimize"]:
        fewer_malloc_arenas()
        elemental_emitter()
    return main()


if __name__ == "__main__":
    sys.exit(console())
