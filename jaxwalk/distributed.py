"""Several processes on one run of ``jaxwalk basin`` or ``jaxwalk search``, through
``jax.distributed`` (docs/distributed.md).

``--distributed`` calls ``jax.distributed.initialize()``, which detects the
cluster (SLURM, Open MPI); ``--coordinator HOST:PORT --num-processes P
--process-id K`` is the explicit form (process 0 runs JAX's coordinator at that
address). Process ``k`` of ``P`` then runs the chunks ``i`` with ``i mod P = k``
(the split of ``--part k/P``) into one folder on a file system they all see. A
process waits for the others' chunks by watching that folder (:func:`wait`): the
chunk files are the work's one record, so the processes meet without a collective
or a message, and process 0 writes the outputs once every chunk is there (in
``search``, every process starts a pass once the pass before is complete).

Every failure is bounded in time:

- flags that do not fit together: one line, exit 2, before JAX is imported
  (:func:`of_args`);
- a coordinator that nothing answers at, or an address process 0 cannot listen
  at: one line, exit 1, within ``--connect-timeout`` seconds (default 300)
  (:func:`join`; a process JAX itself cannot connect aborts with a C++ log);
- a process that dies: JAX's runtime ends the others, at once where it was
  process 0 (the coordinator), else after JAX's heartbeat timeout (100 s); a
  process that stops on an error or an interrupt leaves at once (:func:`leave`),
  so that the others are ended too. What was written stays: rerun to resume.
"""

import os
import socket
import sys
import time
from dataclasses import dataclass

from .errors import ConfigError

CONNECT_TIMEOUT = 300  # s, default of --connect-timeout (jax.distributed.initialize's own default)
SHUTDOWN_TIMEOUT = 86_400  # s: a process done waits this long at exit for the others (process 0 writes last)
POLL = 0.5  # s between two looks at the folder while waiting for other processes' chunks


class Unreachable(Exception):
    """The coordinator cannot be reached or served: the message is one line."""


@dataclass(frozen=True)
class Cluster:
    """How this process joins: ``coordinator`` ``(host, port)``, ``num_processes``
    and ``process_id`` given, or all ``None`` (detected by JAX); ``timeout`` in s."""

    coordinator: tuple[str, int] | None
    num_processes: int | None
    process_id: int | None
    timeout: float


def _address(text: str) -> tuple[str, int]:
    host, _, port = text.rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host  # [::1]:1234
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(f"--coordinator: expected HOST:PORT (a port in 1-65535), got {text!r}")
    return host, int(port)


def of_args(args) -> Cluster | None:
    """The cluster flags of ``args`` checked (no JAX): ``None`` without them.
    ``ConfigError`` (exit 2) where they do not fit together or with ``--part`` and
    ``--max-chunks``."""
    from .config import number

    explicit = {"--coordinator": args.coordinator, "--num-processes": args.num_processes,
                "--process-id": args.process_id}
    given = [k for k, v in explicit.items() if v is not None]
    if not args.distributed and not given:
        if args.connect_timeout is not None:
            raise ConfigError("--connect-timeout: only with --distributed or --coordinator")
        return None
    if args.distributed and given:
        raise ConfigError(f"{given[0]}: not with --distributed, which detects the cluster itself "
                          "(or give --coordinator, --num-processes and --process-id without it)")
    if given and len(given) < 3:
        missing = [k for k in explicit if k not in given]
        raise ConfigError(f"{given[0]}: give --coordinator, --num-processes and --process-id together "
                          f"(missing {', '.join(missing)})")
    flag = "--distributed" if args.distributed else "--coordinator"
    if args.part is not None:
        raise ConfigError(f"--part: not with {flag} (each process takes its share of the chunks itself)")
    if args.max_chunks is not None:
        raise ConfigError(f"--max-chunks: not with {flag} (the other processes would wait for the chunks it leaves)")
    timeout = float(number("--connect-timeout", CONNECT_TIMEOUT if args.connect_timeout is None
                           else args.connect_timeout, "float", 0.0, 7 * 86_400))
    if args.distributed:
        return Cluster(None, None, None, timeout)
    n = number("--num-processes", args.num_processes, "int", 1, 100_000, open_lo=False)
    k = args.process_id
    if not 0 <= k < n:
        raise ConfigError(f"--process-id: must be in [0, {n - 1}] for --num-processes {n}, got {k}")
    return Cluster(_address(args.coordinator), n, k, timeout)


def _reachable(host: str, port: int, timeout: float):
    """Until ``timeout``: a TCP connection to the coordinator (process 0 may start
    later than this one), else :class:`Unreachable`."""
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        try:
            with socket.create_connection((host, port), timeout=max(0.1, min(left, 5.0))):
                return
        except OSError as e:
            if time.monotonic() + 0.25 >= deadline:
                raise Unreachable(f"--coordinator {host}:{port}: nothing answered in {timeout:g} s "
                                  f"({e.strerror or e}); is process 0 running there?") from None
            time.sleep(0.25)


def _servable(host: str, port: int):
    """Process 0 runs the coordinator: ``host`` must be this machine's and ``port`` free."""
    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind((host, port))
    except OSError as e:
        raise Unreachable(f"--coordinator {host}:{port}: process 0 cannot listen there "
                          f"({e.strerror or e}); give an address of its machine and a free port") from None


def join(cluster: Cluster) -> tuple[int, int]:
    """Join the job (``jax.distributed.initialize``), before JAX starts its backend.
    **Returns:** ``(k, P)``, this process's index and the number of processes."""
    if cluster.coordinator is not None and cluster.process_id == 0:
        _servable(*cluster.coordinator)
    elif cluster.coordinator is not None:
        _reachable(*cluster.coordinator, cluster.timeout)
    import jax

    address = None if cluster.coordinator is None else "{}:{}".format(*cluster.coordinator)
    try:
        jax.distributed.initialize(address, cluster.num_processes, cluster.process_id,
                                   initialization_timeout=max(1, round(cluster.timeout)),
                                   shutdown_timeout_seconds=SHUTDOWN_TIMEOUT)
    except (ValueError, TypeError, RuntimeError) as e:  # no cluster detected, ...
        raise ConfigError(f"--distributed: jax.distributed found no cluster ({' '.join(str(e).split())}); "
                          "outside SLURM and Open MPI give --coordinator HOST:PORT --num-processes P "
                          "--process-id K") from None
    return jax.process_index(), jax.process_count()


def joined() -> bool:
    """Whether this process is one of several of a ``jax.distributed`` job."""
    jax = sys.modules.get("jax")
    return jax is not None and jax.distributed.is_initialized() and jax.process_count() > 1


def leave(code: int) -> int:
    """``code``; but a process of several that stops on an error exits at once
    (``os._exit``): at a normal exit it would wait for the others at JAX's
    shutdown barrier, while they wait for its chunks."""
    if code and joined():
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def wait(missing, label: str, stream=None):
    """Return once ``missing()`` (the chunks not yet on disk) is empty: the other
    processes' chunks, written into the shared folder."""
    from .progress import note

    left = missing()
    if left:
        note(f"{label}: waiting for {len(left)} chunks of the other processes", stream)
    while left:
        time.sleep(POLL)
        left = missing()
