"""A resumable run's chunk files: one ``.npz`` per chunk, written atomically, in a
folder whose manifest holds the run's hash (a folder of another run is refused)."""

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from .config import ConfigError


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


def hash_of(data) -> str:
    """SHA-256 of ``data`` as sorted JSON: the key of a resumable run's inputs."""
    return hashlib.sha256(json.dumps(data, sort_keys=True, default=str).encode()).hexdigest()


class Store:
    """``folder/<key>.npz`` for each chunk ``key`` and ``folder/manifest.json``
    (``{"hash": digest, **meta}``); ``label`` names the command in errors."""

    def __init__(self, folder: Path, digest: str, label: str, meta: dict | None = None):
        self.dir, self.digest = Path(folder), digest
        self.dir.mkdir(parents=True, exist_ok=True)
        man = self.dir / "manifest.json"
        if man.exists():
            old = json.loads(man.read_text()).get("hash")
            if old != digest:
                raise ConfigError(f"{label}: {self.dir} holds chunks of another config "
                                  f"(hash {str(old)[:12]} != {digest[:12]}); use another --out or delete it")
        elif any(self.dir.glob("*.npz")):
            raise ConfigError(f"{label}: {self.dir} holds chunks but no manifest; use another --out or delete it")
        else:
            atomic(man, lambda f: f.write(json.dumps({"hash": digest, **(meta or {})}).encode()))

    @staticmethod
    def refuse_other(folder: Path, field: str, value: str, label: str):
        """``ConfigError`` if ``folder``'s manifest records another ``field`` than
        ``value``: a run's cheap early check, before the work that its full hash needs."""
        man = Path(folder) / "manifest.json"
        try:
            old = json.loads(man.read_text()).get(field)
        except (OSError, ValueError):
            return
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

    def save(self, key: str, arrays: dict):
        atomic(self.path(key), lambda f: np.savez(f, **arrays))
