"""What Pinocchio read from a subject URDF, kept on disk so that a later load skips Pinocchio.

:class:`ckf_pin.model.SubjectModel` reads everything the filter needs from the
Pinocchio model once, at load (segment lengths, joint axes, sensor frames, knee
limits). Those numbers are a function of the URDF's bytes, of the code that
reads them and of Pinocchio itself, so they are stored under a hash of all
three (:func:`cache_key`), with a checksum of the numbers; a load of the same URDF then takes them from here,
and Pinocchio (about 0.06 s of every ``ckf-pin run``) is imported only when a
query needs the model itself (forward kinematics, configurations, the viewer).
An edited URDF, an edited ``model.py``, ``checks.py`` or ``conventions.py``, or
another Pinocchio build gives another key. A damaged entry is ignored and rewritten.

The entries live in ``models/`` of the kernels' folder
(:func:`ckf_pin.kernels.kernel_dir`); ``CKF_PIN_MODEL_CACHE=0`` turns the cache off.
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import sys
from pathlib import Path
from typing import Any

ENV_SWITCH = "CKF_PIN_MODEL_CACHE"
"""``0``: never read or write the cache."""
FORMAT = 1
"""Version of the entries' layout (part of the key)."""


def enabled() -> bool:
    """Whether the cache is in use (``CKF_PIN_MODEL_CACHE`` is not ``0``)."""
    return os.environ.get(ENV_SWITCH, "1").strip() != "0"


def _pinocchio_tag() -> str:
    """Pinocchio's build, from its files (name, size, modification time) without importing it.

    Its Python package, and the shared libraries beside it that parse the URDF
    (``libpinocchio*``, ``liburdfdom*``: other wheels of the same installation).
    """
    spec = importlib.util.find_spec("pinocchio")
    if spec is None or spec.origin is None:
        return "none"
    folder = Path(spec.origin).parent
    files = [p for p in folder.iterdir() if p.suffix in (".py", ".so", ".pyd")]
    for lib in {folder.parents[2], folder.parents[3] / "lib"} if len(folder.parents) > 3 else set():
        if lib.is_dir():
            files += [p for pattern in ("libpinocchio*", "liburdfdom*") for p in lib.glob(pattern)]
    parts = []
    for path in sorted(set(files)):
        if path.is_file():
            stat = path.stat()
            parts.append(f"{path.name}:{stat.st_size}:{stat.st_mtime_ns}")
    return "|".join(parts)


def cache_key(urdf_bytes: bytes) -> str:
    """Hash of a URDF's bytes, the code that reads it and Pinocchio's build (hex)."""
    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    h.update(f"format {FORMAT}\n".encode())
    h.update(urdf_bytes)
    for name in ("model.py", "checks.py", "conventions.py", "model_cache.py"):
        h.update((here / name).read_bytes())
    from .kernels import _version

    h.update(f"{sys.version}|numpy {_version('numpy')}|{_pinocchio_tag()}".encode())
    return h.hexdigest()


def _checksum(constants: dict[str, Any]) -> str:
    """Hash of an entry's constants (a damaged entry, however plausible its numbers, does not match)."""
    return hashlib.sha256(json.dumps(constants, sort_keys=True).encode()).hexdigest()


def cache_dir() -> Path:
    """Where entries are kept: ``models/`` of the kernels' folder."""
    from .kernels import kernel_dir

    return kernel_dir() / "models"


def load(key: str) -> dict[str, Any] | None:
    """The entry of ``key``, or None (none, unreadable, another key inside, or the cache is off)."""
    if not enabled():
        return None
    path = cache_dir() / f"{key}.json"
    try:
        entry = json.loads(path.read_text())
    except (OSError, ValueError, RecursionError):
        return None
    if not isinstance(entry, dict) or entry.get("key") != key or not isinstance(entry.get("constants"), dict):
        return None
    if entry.get("checksum") != _checksum(entry["constants"]):
        return None
    return entry["constants"]


def discard(key: str) -> None:
    """Remove the entry of ``key`` (if any)."""
    (cache_dir() / f"{key}.json").unlink(missing_ok=True)


def store(key: str, constants: dict[str, Any]) -> None:
    """Write the entry of ``key`` (atomically; nothing when the folder is not writable or the cache is off)."""
    if not enabled():
        return
    from .errors import InputError
    from .safeio import write_text_atomic

    directory = cache_dir()
    try:
        directory.mkdir(parents=True, exist_ok=True)
        write_text_atomic(directory / f"{key}.json",
                          json.dumps({"key": key, "checksum": _checksum(constants), "constants": constants}))
    except (OSError, InputError):
        return  # a read-only installation: loads stay correct, only slower
    _prune(directory)


MAX_ENTRIES = 256
"""Entries kept; beyond, the least recently written are removed."""


def _prune(directory: Path) -> None:
    try:
        entries = sorted(directory.glob("*.json"), key=lambda p: p.stat().st_mtime_ns)
        for old in entries[:max(0, len(entries) - MAX_ENTRIES)]:
            old.unlink(missing_ok=True)
    except OSError:
        return  # another process pruned the same files
