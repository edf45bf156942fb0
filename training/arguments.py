"""Checks of command-line arguments that name files, done before any work starts.

The ``cplx-marl`` commands call these where an argument enters, so that a bad path is one
line naming the option (exit code 2) before a simulation or an evaluation has run, not a
traceback after it. :class:`ArgumentError` is what :func:`cplx_marl.studies.cli.main` prints.
"""

from __future__ import annotations

import os
import zipfile
from pathlib import Path

from cplx_marl.errors import FormationError


class ArgumentError(FormationError):
    """A command-line argument that cannot be used; the message starts with the option."""


def output_dir(path: str | os.PathLike, option: str) -> Path:
    """Create the folder ``path`` (and its parents) now, or say why it cannot be one."""
    p = Path(path)
    for parent in [p, *p.parents]:
        if parent.exists() and not parent.is_dir():
            where = "is a file" if parent == p else f"is below the file {parent}"
            raise ArgumentError(f"{option} {str(p)!r}: {where}, not a folder")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ArgumentError(
            f"{option} {str(p)!r}: cannot create the folder ({exc.strerror or exc})"
        ) from None
    if not os.access(p, os.W_OK | os.X_OK):
        raise ArgumentError(f"{option} {str(p)!r}: the folder is not writable")
    return p


def output_file(path: str | os.PathLike, option: str) -> Path:
    """Check that a file can be written at ``path`` (its folder is created); nothing is
    written yet."""
    p = Path(path)
    if p.is_dir():
        raise ArgumentError(f"{option} {str(p)!r}: is a folder, not a file")
    output_dir(p.parent if str(p.parent) else ".", option)
    if p.exists() and not os.access(p, os.W_OK):
        raise ArgumentError(f"{option} {str(p)!r}: the file is not writable")
    return p


def input_file(path: str | os.PathLike, option: str) -> Path:
    """An existing, readable file."""
    p = Path(path)
    if not p.exists():
        raise ArgumentError(f"{option} {str(p)!r}: no such file")
    if not p.is_file():
        raise ArgumentError(f"{option} {str(p)!r}: is not a file")
    if not os.access(p, os.R_OK):
        raise ArgumentError(f"{option} {str(p)!r}: the file is not readable")
    return p


def model_zip(path: str | os.PathLike, option: str) -> Path:
    """An SB3 model archive that is a complete zip file (checked by its CRCs)."""
    p = input_file(path, option)
    try:
        with zipfile.ZipFile(p) as zf:
            bad = zf.testzip()
            names = set(zf.namelist())
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise ArgumentError(
            f"{option} {str(p)!r}: not a readable model archive (corrupt or truncated zip: {exc})"
        ) from None
    if bad is not None:
        raise ArgumentError(f"{option} {str(p)!r}: corrupt model archive (bad CRC in {bad})")
    if "data" not in names:
        raise ArgumentError(
            f"{option} {str(p)!r}: a zip file, but not a stable-baselines3 model (no 'data' entry)"
        )
    return p
