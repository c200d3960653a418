"""Versioned JSON artefacts, written atomically.

Every artefact is a JSON object with ``"schema"`` (its kind, e.g.
``"spfs.model"``) and ``"schema_version"`` (an integer). Files are written
to a temporary file in the target directory and renamed into place, so a
crash never leaves half a file. No pickle anywhere.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import shutil
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from toolbox.errors import SchemaError, ToolboxError

__all__ = [
    "atomic_write_json",
    "atomic_write_text",
    "jsonable",
    "load_artefact",
    "section_digests",
    "staged_set",
]


def jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays, tuples, complex and non-finite floats to plain JSON.

    Parameters
    ----------
    obj : Any
        A value to be written as JSON.

    Returns
    -------
    Any
        The same value in plain JSON types.
    """
    import numpy as np

    if isinstance(obj, Mapping):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.floating, float)):
        val = float(obj)
        return val if math.isfinite(val) else None
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    return obj


def section_digests(sections: Mapping[str, Any]) -> dict[str, str]:
    """SHA-256 of each section of a document, over its canonical JSON (sorted keys, no spaces).

    A document read back from its file gives the same digests as the one written, so an
    edit of a section after it was written changes that section's digest.

    Parameters
    ----------
    sections : Mapping[str, Any]
        ``{section name: value}``, the parts of a document.

    Returns
    -------
    dict[str, str]
        ``{section name: hex SHA-256}``.
    """
    return {
        str(k): hashlib.sha256(
            json.dumps(
                jsonable(v),
                sort_keys=True,
                ensure_ascii=False,
                allow_nan=False,
                separators=(",", ":"),
            ).encode()
        ).hexdigest()
        for k, v in sections.items()
    }


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_json(
    path: str | os.PathLike, data: Mapping[str, Any], check: Callable[[Path], Any] | None = None
) -> Path:
    """Write ``data`` as indented JSON to ``path`` atomically; returns the path.

    ``check`` is called on the written temporary file before it replaces ``path``
    (e.g. reading it back against its schema); if it raises, ``path`` is left as it was.

    Parameters
    ----------
    path : str | os.PathLike
        The file written.
    data : Mapping[str, Any]
        The document.
    check : Callable[[Path], Any], optional
        Called on the temporary file before it replaces ``path``.

    Returns
    -------
    Path
        ``path``.
    """
    text = json.dumps(jsonable(data), indent=1, ensure_ascii=False, allow_nan=False)
    return atomic_write_text(path, text, check)


def atomic_write_text(
    path: str | os.PathLike, text: str, check: Callable[[Path], Any] | None = None
) -> Path:
    """Write ``text`` (plus a final newline) to ``path`` atomically; returns the path.

    Temporaries left beside ``path`` by a killed writer are removed first.

    Parameters
    ----------
    path : str | os.PathLike
        The file written.
    text : str
        The text.
    check : Callable[[Path], Any], optional
        Called on the temporary file before it replaces ``path``.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    for stale in path.parent.glob(f".{path.name}.*.tmp"):
        stale.unlink(missing_ok=True)
    text = text.rstrip("\n")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 would differ from the figures' mode
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text + "\n")
            fh.flush()
            os.fsync(fh.fileno())
        if check is not None:
            check(Path(tmp))
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_artefact(
    path: str | os.PathLike, schema: str, version: int, required: tuple[str, ...] = ()
) -> dict[str, Any]:
    """Load a JSON artefact and check its schema name, version and top-level keys.

    Parameters
    ----------
    path : str | os.PathLike
        The file.
    schema : str
        The schema name the document must declare.
    version : int
        The schema version it must have.
    required : tuple[str, ...], optional
        The top-level keys it must hold.

    Returns
    -------
    dict[str, Any]
        The document.

    Raises
    ------
    SchemaError
        When the file is missing, is not JSON, or does not match.
    """
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise SchemaError(f"{path}: no such file") from exc
    except json.JSONDecodeError as exc:
        raise SchemaError(f"{path}: not valid JSON ({exc.msg} at line {exc.lineno})") from exc
    except UnicodeDecodeError as exc:
        raise SchemaError(
            f"{path}: not UTF-8 text (byte {exc.start}); is it the file the toolbox wrote?"
        ) from exc
    except IsADirectoryError as exc:
        raise SchemaError(f"{path}: is a directory, not a JSON file") from exc
    if not isinstance(data, dict):
        raise SchemaError(f"{path}: expected a JSON object at the top level")
    if data.get("schema") != schema:
        raise SchemaError(f"{path}: schema is {data.get('schema')!r}, expected {schema!r}")
    if data.get("schema_version") != version:
        raise SchemaError(
            f"{path}: schema_version {data.get('schema_version')!r} is not supported "
            f"(this toolbox reads version {version}); regenerate the file"
        )
    missing = [k for k in required if k not in data]
    if missing:
        raise SchemaError(f"{path}: missing required key(s) {missing}")
    return data


@contextlib.contextmanager
def staged_set(out: str | os.PathLike):
    """Write a set of artefacts into a staging directory, then move them into ``out`` together.

    Yields the staging directory (inside ``out``, hidden). When the block
    completes, each of its entries replaces the one of the same name in ``out``
    (directories whole); when it raises, ``out`` keeps its previous set and the
    stage is removed. Stages left by a killed process are removed next time (a live
    writer's stage never is).

    Parameters
    ----------
    out : str | os.PathLike
        The directory the artefacts end in.

    Yields
    ------
    Path
        The staging directory.

    Raises
    ------
    ToolboxError
        When another process is writing a set into ``out`` at the same time: nothing of
        this one is written, and the other's set is left to complete whole.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with _writer_lock(out):
        for stale in out.glob(".spfs-stage-*"):
            shutil.rmtree(stale, ignore_errors=True)
        stage = Path(tempfile.mkdtemp(prefix=".spfs-stage-", dir=out))
        try:
            yield stage
            for entry in sorted(stage.iterdir()):  # directories (figures/) before the index file
                target = out / entry.name
                if entry.is_dir() and target.is_dir():
                    old = stage / f".old-{entry.name}"
                    os.replace(target, old)
                os.replace(entry, target)
        finally:
            shutil.rmtree(stage, ignore_errors=True)


@contextlib.contextmanager
def _writer_lock(out: Path):
    """Hold an advisory lock on the directory ``out`` while a set is staged and moved there
    (no lock file is left behind); refuse if another process holds it."""
    try:
        import fcntl
    except ImportError:  # no advisory locks on this platform: one writer is assumed
        yield
        return
    fd = os.open(out, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ToolboxError(
                f"{out}: another process is writing its results there now; nothing of this "
                "run was written into it, and the other's set stays whole. Run again when it "
                "has finished, or give another --out"
            ) from None
        yield
    finally:
        os.close(fd)  # releases the lock
