"""Progress bars of long work (tqdm on stderr), one rule for when they show."""

from __future__ import annotations

from typing import Any

LONG_TRIAL_FRAMES = 40_000
"""Trials of at least this many frames (about 7 minutes at 100 Hz) show progress bars."""


class _NoBar:
    """Stands in for a bar that is not shown."""

    def update(self, n: int = 1) -> None:
        """Nothing to show."""

    def close(self) -> None:
        """Nothing to close."""

    def __enter__(self) -> _NoBar:
        return self

    def __exit__(self, *exc: object) -> None:
        return None


def progress_bar(enabled: bool, frames: int, total: int, desc: str, unit: str = "frame",
                 min_frames: int = LONG_TRIAL_FRAMES) -> Any:
    """A tqdm bar when ``enabled`` and the trial is long (``frames`` >= ``min_frames``), else a no-op.

    Parameters
    ----------
    enabled : bool
        The user asked for progress (``--no-progress`` turns it off).
    frames : int
        Length of the trial, frames (decides whether it is long).
    total : int
        Steps of this bar (frames, files or sensors).
    desc, unit : str
        The bar's label and unit.
    min_frames : int
        The shortest trial that shows the bar (default :data:`LONG_TRIAL_FRAMES`).

    Returns
    -------
    object with ``update(n)``, ``close()`` and use as a context manager.
    """
    if not enabled or frames < min_frames:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, unit_scale=unit == "frame", leave=False)
