"""Files mgmpc writes: names made from problem names, directories checked first, atomic JSON.

Every file the project writes lands inside the directory the user named:

* :func:`slug` turns a problem's ``name`` (which comes from a problem file, so from anyone) into a
  file-name component without path separators, ``..``, leading dots or drive letters;
* :func:`output_file` joins a directory and such a name and refuses a result outside the directory;
* :func:`check_output_dir` runs *before* any work: the directory must exist or be creatable in an
  existing parent, and must accept a file;
* :func:`write_json` writes strict JSON (no bare ``NaN``/``Infinity``; non-finite numbers become
  ``null``) through a temporary file in the same directory and an atomic rename, so an interrupt or
  a crash leaves the old file or the new one, never half of one.
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
import tempfile
import unicodedata
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from mgmpc.errors import ConfigError

__all__ = ["slug", "output_file", "check_output_dir", "check_output_file", "strict_json",
           "write_json", "write_text_atomic", "write_bytes_atomic", "MAX_SLUG_LENGTH"]

#: Longest file-name stem :func:`slug` returns (file systems allow 255 bytes per name).
MAX_SLUG_LENGTH = 80
_RESERVED = {"CON", "PRN", "AUX", "NUL", *(f"COM{i}" for i in range(10)),
             *(f"LPT{i}" for i in range(10))}


def slug(name: str, default: str = "problem") -> str:
    """A safe file-name stem made from ``name``.

    Accents are dropped (``ü`` -> ``u``); letters, digits, ``.``, ``-`` and ``_`` of ASCII are
    kept, every other run of characters (path separators, spaces, control characters, other
    non-ASCII) becomes one ``_``, together with the dots next to it; leading and trailing
    ``.``, ``-`` and ``_`` are stripped (no hidden files, no ``..``), runs of dots collapse to one,
    the result is cut to :data:`MAX_SLUG_LENGTH` characters and Windows device names get a ``_``.

    Parameters
    ----------
    name : str
        Typically a problem's ``name`` from its file.
    default : str
        Returned when nothing of ``name`` is left (``""``, ``".."``, ``"///"``).

    Returns
    -------
    str
        Never empty, never containing ``/``, ``\\`` or ``..``.

    Examples
    --------
    >>> slug("../escaped"), slug("/etc/passwd"), slug("robot v2"), slug("..")
    ('escaped', 'etc_passwd', 'robot_v2', 'problem')
    """
    s = unicodedata.normalize("NFKD", str(name))  # "ü" -> "u" + combining mark, dropped below
    s = "".join(c for c in s if not unicodedata.combining(c))
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", s)
    s = re.sub(r"[._-]*_[._-]*", "_", s)  # "_.._" (from "/../") -> "_"
    s = re.sub(r"\.{2,}", ".", s)
    s = s.strip("._-")[:MAX_SLUG_LENGTH].strip("._-")
    if not s:
        return default
    if s.split(".")[0].upper() in _RESERVED:
        s = "_" + s
    return s


def output_file(directory: str | Path, filename: str) -> Path:
    """``directory / filename``, refused when it would lie outside ``directory``.

    Parameters
    ----------
    directory : str or pathlib.Path
        The directory the user named.
    filename : str
        A file name (use :func:`slug` for names that come from problem files).

    Returns
    -------
    pathlib.Path
        The joined path, inside ``directory``.

    Raises
    ------
    ConfigError
        When ``filename`` has a directory part or ``..`` and so would escape ``directory``.
    """
    d = Path(directory)
    out = d / filename
    if Path(filename).name != filename or filename in ("", ".", ".."):
        raise ConfigError(f"output file name {filename!r}: expected a plain file name inside "
                          f"{d}, found a path; make the name with mgmpc.outputs.slug().")
    if os.path.commonpath([d.resolve(), out.resolve()]) != str(d.resolve()):
        raise ConfigError(f"output file {out}: resolves outside the directory {d}; "
                          f"make the name with mgmpc.outputs.slug().")
    return out


def check_output_dir(directory: str | Path, what: str) -> Path:
    """Make sure ``directory`` can receive files, before any work starts; create it if needed.

    The directory is created only when its parent exists (a typo in a deep path is an error, not
    a tree of new folders).

    Parameters
    ----------
    directory : str or pathlib.Path
        Where files will be written.
    what : str
        The option that named it, for the message (``"--plot"``).

    Returns
    -------
    pathlib.Path
        The directory.

    Raises
    ------
    ConfigError
        When it is a file, when it and its parent are missing, or when a file cannot be created in it.
    """
    d = Path(directory)
    if d.exists() and not d.is_dir():
        raise ConfigError(f"{what} {d}: expected a directory, found a file; give a directory path.")
    if not d.exists():
        parent = d.parent
        if not parent.is_dir():
            raise ConfigError(f"{what} {d}: the directory does not exist and neither does its "
                              f"parent {parent}; create it first (mkdir -p {d}) or fix the path.")
        try:
            d.mkdir()
        except OSError as exc:
            raise ConfigError(f"{what} {d}: the directory does not exist and cannot be created "
                              f"({exc.strerror}); give a writable directory.") from None
    try:
        fd, probe = tempfile.mkstemp(dir=d, prefix=".mgmpc-write-test-")
    except OSError as exc:
        raise ConfigError(f"{what} {d}: cannot write into the directory ({exc.strerror}); give a "
                          f"writable directory.") from None
    os.close(fd)
    os.unlink(probe)
    return d


def check_output_file(path: str | Path, what: str) -> Path:
    """Check, before any work, that ``path`` can be written (its directory via :func:`check_output_dir`).

    Parameters
    ----------
    path : str or pathlib.Path
        The file the user named (``--json out/run.json``).
    what : str
        The option that named it, for the message.

    Returns
    -------
    pathlib.Path
        ``path`` itself.

    Raises
    ------
    ConfigError
        When ``path`` is a directory or its directory cannot receive files.
    """
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{what} {p}: expected a file name, found a directory; give e.g. "
                          f"{p / 'run.json'}.")
    check_output_dir(p.parent, what)
    return p


def strict_json(obj: Any) -> Any:
    """``obj`` with numpy values turned into Python ones and non-finite floats into ``None``.

    Parameters
    ----------
    obj : Any
        Dicts, lists, tuples, numbers, strings, numpy scalars and arrays.

    Returns
    -------
    Any
        Serialisable by ``json.dumps(..., allow_nan=False)``.
    """
    np = sys.modules.get("numpy")  # a numpy value exists only once numpy is imported: no import
    if np is not None and isinstance(obj, np.ndarray):
        return strict_json(obj.tolist())
    if np is not None and isinstance(obj, np.generic):
        return strict_json(obj.item())
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, Mapping):
        return {str(k): strict_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [strict_json(v) for v in obj]
    if obj is None or isinstance(obj, (str, int, bool)):
        return obj
    raise TypeError(f"strict_json: cannot serialise {type(obj).__name__}")


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` as UTF-8 to ``path`` (whose directory must exist) with
    :func:`write_bytes_atomic`; returns ``path`` as a :class:`~pathlib.Path`."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def write_bytes_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same directory and a rename.

    Parameters
    ----------
    path : str or pathlib.Path
        Destination; its directory must exist.
    data : bytes
        Content.

    Returns
    -------
    pathlib.Path
    """
    p = Path(path)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return p


def write_json(path: str | Path, data: Any, indent: int | None = None) -> Path:
    """Write ``data`` as strict JSON (:func:`strict_json`), atomically (:func:`write_text_atomic`).

    Parameters
    ----------
    path : str or pathlib.Path
        Destination file.
    data : Any
        JSON-like data; NaN and infinities are written as ``null``.
    indent : int, optional
        Pretty-printing indent.

    Returns
    -------
    pathlib.Path
    """
    return write_text_atomic(path, json.dumps(strict_json(data), indent=indent, allow_nan=False))
