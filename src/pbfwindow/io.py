"""Atomic result files and output paths that stay inside --out.

Every result is written to a temporary file in the same folder and renamed into
place, so an interrupted run never leaves a half-written CSV/JSON/PNG behind.
"""

from __future__ import annotations

import csv
import hashlib
import io as _io
import json
import os
import tempfile
import tomllib
from contextlib import contextmanager
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np
from pydantic import BaseModel

from .errors import InputError


def out_dir(path: str | os.PathLike) -> Path:
    """Create (if needed) and return the output folder."""
    p = Path(path).expanduser().resolve()
    if p.exists() and not p.is_dir():
        raise InputError("--out", str(path), "must be a folder, not a file")
    p.mkdir(parents=True, exist_ok=True)
    return p


def inside(root: str | os.PathLike, name: str) -> Path:
    """Path of `name` under `root`; refuses names that escape it (.., absolute)."""
    root_p = Path(root).resolve()
    p = (root_p / name).resolve()
    if p != root_p and root_p not in p.parents:
        raise InputError("output path", name, f"must stay inside {root_p}")
    return p


@contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path next to `path`; rename it onto `path` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".tmp" + path.suffix,
                               dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; results are ordinary files
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_text(path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def _jsonable(obj):
    if isinstance(obj, BaseModel):          # a typed record: its model_dump
        return _jsonable(obj.model_dump())
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, (np.floating,)):
        obj = float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.bool_,)):
        return bool(obj)
    if isinstance(obj, float) and (obj != obj or obj in (float("inf"), float("-inf"))):
        return None
    return obj


def write_json(path, data) -> Path:
    return write_text(path, json.dumps(_jsonable(data), indent=2) + "\n")


def existing_file(path, what: str) -> Path:
    """The path of a file that must exist; a missing one is an InputError naming `what`."""
    p = Path(path)
    if not p.is_file():
        raise InputError(what, str(path), "file not found")
    return p


def file_digest(path) -> str:
    """A file's content hash (sha256, 16 hex digits): its identity wherever it lies."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:16]


def read_json(path, what: str = "JSON file") -> dict:
    p = existing_file(path, what)
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(what, str(path), f"is not valid JSON ({exc})") from None


def write_csv(path, header: Sequence[str], rows: Iterable[Sequence]) -> Path:
    buf = _io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([_fmt(v) for v in r])
    return write_text(path, buf.getvalue())


def _fmt(v):
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.6g}"
    return v


def read_csv(path, required: Sequence[str], what: str = "CSV file") -> list[dict]:
    """Read a CSV (lines starting with # are comments) and check its columns.

    Numeric-looking cells are returned as float; others as str.
    """
    p = existing_file(path, what)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(what, str(path), "is not a UTF-8 text file") from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError(what, str(path), f"has no header; needs columns {list(required)}")
    reader = csv.DictReader(lines)
    cols = [c.strip() for c in (reader.fieldnames or [])]
    missing = [c for c in required if c not in cols]
    if missing:
        raise InputError(what, str(path), f"lacks column(s) {missing}; has {cols}")
    rows = []
    for i, raw in enumerate(reader, start=2):
        row = {}
        for k, v in raw.items():
            if k is None:
                raise InputError(what, str(path), f"row {i} has more cells than the header")
            k = k.strip()
            v = (v or "").strip()
            try:
                row[k] = float(v)
            except ValueError:
                row[k] = v
        for c in required:
            if not isinstance(row.get(c), float):
                raise InputError(f"{what} row {i} column {c}", row.get(c), "must be a number")
        rows.append(row)
    if not rows:
        raise InputError(what, str(path), "has a header but no data rows")
    return rows


def read_toml(path, what: str = "TOML file") -> dict:
    """A TOML file as a dict; a missing or malformed file is an InputError."""
    p = existing_file(path, what)
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InputError(what, str(path), f"is not valid TOML ({exc})") from None


def save_npz(path, **arrays) -> Path:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
    return Path(path)


def load_npz(path, what: str = "state file") -> dict:
    p = existing_file(path, what)
    try:
        with np.load(p, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception as exc:  # corrupt zip, pickled content, ...
        raise InputError(what, str(path), f"is not a readable npz file ({exc})") from None
