"""Estimator settings in TOML: an experiment's ``[settings]`` table, or ``--settings FILE`` of ``run`` and ``batch``.

Every value is checked by :class:`~ckf_pin.estimator.EstimatorSettings` itself (types, choices,
ranges), and a refusal names the file and the ``settings.<key>`` it is about.
"""

from __future__ import annotations

import typing
from collections.abc import Iterable
from pathlib import Path

from .errors import InputError
from .tomlfile import read_toml, refuse_unknown_keys


def settings_table(source: str, table: object, refused: Iterable[str]) -> dict:
    """The validated fields of a ``[settings]`` table.

    Parameters
    ----------
    source : str
        The file the table comes from (named in errors).
    table : object
        The parsed table.
    refused : iterable of str
        Fields set elsewhere (an experiment's grid, a command-line option): refused here.

    Returns
    -------
    dict
        ``{field: value}`` of the table, each value as EstimatorSettings holds it.
    """
    from .estimator import EstimatorSettings

    if not isinstance(table, dict):
        raise InputError(source, "settings", f"expected a table [settings], got {table!r}")
    allowed = set(typing.get_type_hints(EstimatorSettings)) - set(refused)
    bad = sorted(set(table) - allowed)
    if bad:
        raise InputError(source, f"settings.{bad[0]}",
                         f"unknown estimator setting; expected some of {sorted(allowed)}")
    try:  # the settings validate themselves (types, choices, ranges)
        checked = EstimatorSettings(**table)
    except InputError as exc:
        raise InputError(source, f"settings.{exc.field}", exc.problem) from None
    return {name: getattr(checked, name) for name in table}


COMMAND_LINE_SETTINGS = ("algorithm", "mode", "init", "paper", "sigma_dist_m")
"""EstimatorSettings fields that ``run`` and ``batch`` take from their own options (--algorithm, --causal,
--init, --paper-settings, --sigma-dist), never from a settings file."""


def read_settings_file(path: str | Path) -> dict:
    """The ``[settings]`` table of a settings file (``ckf-pin run/batch --settings FILE``), validated.

    The file holds one table, ``[settings]``, with the keys of an experiment file's ``[settings]``
    (docs/file-formats.md) except those the command line sets (:data:`COMMAND_LINE_SETTINGS`).

    Raises
    ------
    InputError
        Naming the file and the key: a missing or unparsable file, another top-level key, an
        unknown or command-line setting, a bad value.
    """
    meta = read_toml(path, "settings file not found")
    refuse_unknown_keys(path, meta, ("settings",))
    if "settings" not in meta:
        raise InputError(str(path), "settings", "missing; expected a [settings] table")
    return settings_table(str(path), meta["settings"], COMMAND_LINE_SETTINGS)
