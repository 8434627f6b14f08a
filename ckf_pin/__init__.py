"""ckf-pin: lower-limb kinematics from three IMUs and pelvis-ankle distances.

A constrained Kalman filter (CKF-3IMU, CKF-3IMU+D) on a subject model that
Pinocchio loads from a subject-scaled URDF.

:class:`SubjectModel` and :class:`BodyPose` are imported on first use, so that
``import ckf_pin`` (and ``ckf-pin --help``) loads neither Pinocchio nor numba.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .errors import CkfPinError, InputError, ModelError

if TYPE_CHECKING:
    from .model import BodyPose, SubjectModel

__version__ = "0.1.0"


def _source_checkout_subpackages() -> None:
    """In a source checkout (Python started in the clone, so ``./ckf_pin`` is this package), find
    ``ckf_pin.calibration``, ``.viz``, ``.urdf`` and ``.examples`` in the top-level folders that
    pyproject.toml maps them from, as an installed package has them."""
    import importlib.abc
    import importlib.util
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    pyproject = root / "pyproject.toml"
    if not ((root / "calibration" / "__init__.py").is_file() and pyproject.is_file()
            and 'name = "ckf-pin"' in pyproject.read_text(errors="replace")):
        return
    mapped = {f"{__name__}.{sub}": root / sub for sub in ("calibration", "viz", "urdf", "examples")}

    class CheckoutFinder(importlib.abc.MetaPathFinder):
        def find_spec(self, fullname, path=None, target=None):
            folder = mapped.get(fullname)
            if folder is None or not (folder / "__init__.py").is_file():
                return None
            return importlib.util.spec_from_file_location(fullname, folder / "__init__.py",
                                                          submodule_search_locations=[str(folder)])

    if not any(type(f).__name__ == "CheckoutFinder" for f in sys.meta_path):
        sys.meta_path.append(CheckoutFinder())  # after the installed finders: only what they do not find


_source_checkout_subpackages()

__all__ = ["BodyPose", "CkfPinError", "InputError", "ModelError", "SubjectModel", "__version__"]

_LAZY = {"BodyPose": "model", "SubjectModel": "model"}


def __getattr__(name: str) -> Any:
    """Import :mod:`ckf_pin.model`'s classes on first access."""
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
