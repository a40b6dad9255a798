"""What the studies write: :func:`write_json` (the one JSON writer), :func:`hash_of`
(the one input hash) and :class:`Store`, the one resumption scheme: a folder whose
manifest holds the run's hash (a folder of another run is refused), with one file
per chunk (``.npz``), phase (:meth:`Store.phase`) or pytree checkpoint
(:meth:`Store.save_tree`), each written atomically."""

import hashlib
import json
import os
import time
from pathlib import Path

import numpy as np

from .errors import ConfigError


def atomic(path: Path, write):
    """Write ``path`` through a temporary file: a killed run never leaves half a file."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_json(path: Path, data: dict):
    """``data`` as indented JSON at ``path``, atomically (the one JSON writer)."""
    atomic(Path(path), lambda f: f.write(json.dumps(data, indent=2).encode()))


def hash_of(data, *arrays) -> str:
    """SHA-256 of ``data`` as sorted JSON, then of each array's float64 bytes: the
    key of a resumable run's inputs."""
    h = hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode())
    for a in arrays:
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()


def manifest(folder: Path) -> dict | None:
    """The manifest of a run's folder (``None`` if it has none, or an unreadable one)."""
    try:
        return json.loads((Path(folder) / "manifest.json").read_text())
    except (OSError, ValueError):
        return None


class Store:
    """``folder/<key>.npz`` for each chunk ``key`` and ``folder/manifest.json``
    (``{"hash": digest, **meta}``); ``label`` names the command in errors."""

    def __init__(self, folder: Path, digest: str, label: str, meta: dict | None = None):
        self.dir, self.digest = Path(folder), digest
        self.dir.mkdir(parents=True, exist_ok=True)
        man = manifest(self.dir)
        if man is not None:
            old = man.get("hash")
            if old != digest:
                raise ConfigError(f"{label}: {self.dir} holds chunks of another config "
                                  f"(hash {str(old)[:12]} != {digest[:12]}); use another --out or delete it")
        elif any(self.dir.glob("*.npz")):
            raise ConfigError(f"{label}: {self.dir} holds chunks but no manifest; use another --out or delete it")
        else:
            write_json(self.dir / "manifest.json", {"hash": digest, **(meta or {})})

    @staticmethod
    def refuse_other(folder: Path, field: str, value: str, label: str):
        """``ConfigError`` if ``folder``'s manifest records another ``field`` than
        ``value``: a run's cheap early check, before the work that its full hash needs."""
        old = (manifest(folder) or {}).get(field)
        if old is not None and old != value:
            raise ConfigError(f"{label}: {Path(folder)} holds chunks of another config "
                              f"({field} hash {str(old)[:12]} != {value[:12]}); use another --out or delete it")

    def path(self, key: str) -> Path:
        return self.dir / f"{key}.npz"

    def has(self, key: str) -> bool:
        return self.path(key).exists()

    def load(self, key: str) -> dict | None:
        """The chunk's arrays, ``None`` if it is absent or unreadable."""
        try:
            with np.load(self.path(key)) as f:
                return {k: f[k] for k in f.files}
        except (OSError, ValueError, KeyError):
            return None

    def phase(self, key: str, compute) -> dict:
        """A resumable phase: ``compute()`` (a dict of arrays) run and kept the first
        time, loaded on a rerun; either way its arrays as loaded (so a resumed run
        sees the same values) plus ``seconds``, the time ``compute`` took."""
        got = self.load(key)
        if got is None:
            t = time.time()
            arrays = compute()
            self.save(key, {**arrays, "seconds": np.array(time.time() - t)})
            got = self.load(key)
        return got

    def save_tree(self, key: str, tree):
        """A pytree of arrays (e.g. an optimiser's state) as ``<key>.eqx``, atomically."""
        import equinox as eqx

        atomic(self.dir / f"{key}.eqx", lambda f: eqx.tree_serialise_leaves(f, tree))

    def load_tree(self, key: str, like):
        """The pytree saved under ``key``, shaped as ``like``; ``None`` if absent or unreadable."""
        import equinox as eqx

        try:
            return eqx.tree_deserialise_leaves(self.dir / f"{key}.eqx", like)
        except (OSError, ValueError, RuntimeError):
            return None

    def save(self, key: str, arrays: dict):
        atomic(self.path(key), lambda f: np.savez(f, **arrays))
