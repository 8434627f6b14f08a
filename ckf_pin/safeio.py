"""Writing without losing data: atomic files, guarded outputs, trials written as a whole.

Every file ckf_pin writes goes through :func:`atomic_file`: it is written to a
temporary name in the same directory and renamed over the target only when
complete, so a failure (disk full, a crash, Ctrl-C) leaves the old file intact
and no partial file. :func:`check_output` refuses an output that exists
(without ``force``) or that is one of the command's own inputs.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from .errors import InputError


def _umask() -> int:
    """The process's umask (read by setting it and putting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def usual_permissions(path: Path) -> None:
    """Give a temporary file or directory the mode ``open()`` or ``mkdir()`` would have (not owner-only)."""
    os.chmod(path, (0o777 if path.is_dir() else 0o666) & ~_umask())


@contextlib.contextmanager
def atomic_file(path: str | Path, keep_suffix: bool = False, suffix: str | None = None) -> Iterator[Path]:
    """A temporary path beside ``path``; on success it replaces ``path``, on failure it is removed.

    Parameters
    ----------
    path : path
        The file to write.
    keep_suffix : bool
        End the temporary name in ``path``'s suffix (for writers that pick the format from it,
        such as matplotlib's ``savefig``).
    suffix : str, optional
        End the temporary name in exactly this (for writers that append their own suffix
        otherwise, such as ezc3d's ``.c3d``).

    Raises
    ------
    InputError
        When the directory of ``path`` does not exist or cannot be written.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise InputError(str(path), "output", f"directory {path.parent} does not exist")
    try:
        end = f".tmp{suffix}" if suffix is not None else f".tmp{path.suffix}" if keep_suffix else ".tmp"
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=end, dir=path.parent)
    except OSError as exc:
        raise InputError(str(path), "output", f"cannot write in {path.parent}: {exc.strerror}") from None
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        yield tmp
        usual_permissions(tmp)  # mkstemp's file is owner-only (0600)
        os.replace(tmp, path)
    except OSError as exc:
        raise InputError(str(path), "output", f"could not be written: {exc.strerror or exc}; the previous file, if "
                         "any, is unchanged") from None
    finally:
        if tmp.exists():
            tmp.unlink()


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write a text file atomically (UTF-8)."""
    with atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def check_output(path: str | Path, inputs: Iterable[str | Path] = (), force: bool = False,
                 option: str = "--output") -> Path:
    """Refuse an output that overwrites one of the inputs, or an existing one without ``force``.

    Parameters
    ----------
    path : path
        The output file or directory.
    inputs : paths
        Files and directories the command reads (an output inside an input
        directory that is one of its files is refused too).
    force : bool
        Allow replacing an existing output that is not an input.
    """
    if str(path).strip() == "":  # Path("") is the current directory
        raise InputError("command line", option, "empty; expected a file or directory name")
    out = Path(path)
    resolved = out.resolve()
    for item in inputs:
        src = Path(item).resolve()
        same = resolved == src or (out.exists() and src.exists() and os.path.samefile(out, src))
        if same or (src.is_dir() and resolved.parent == src and resolved.exists()):
            raise InputError(str(out), option, f"would overwrite the input {item}; choose another output")
    if out.exists() and not force:
        raise InputError(str(out), option, "already exists; pass --force to replace it")
    return out


@contextlib.contextmanager
def atomic_directory(path: str | Path, force: bool = False) -> Iterator[Path]:
    """A staging directory whose files replace ``path``'s on success (a trial is written as a whole).

    Files of the old directory that the new one does not write are kept.
    """
    directory = Path(path)
    if directory.exists() and not directory.is_dir():
        raise InputError(str(directory), "output", "exists and is not a directory")
    if directory.is_dir() and any(directory.iterdir()) and not force:
        raise InputError(str(directory), "output", "already exists and is not empty; pass --force to replace it")
    try:
        directory.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=".staging-", dir=directory))
    except OSError as exc:
        raise InputError(str(directory), "output", f"cannot write: {exc.strerror}") from None
    try:
        yield staging
        # trial.toml last: a reader never sees a trial.toml whose files are not all there
        for f in sorted(staging.iterdir(), key=lambda p: p.name == "trial.toml"):
            os.replace(f, directory / f.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
