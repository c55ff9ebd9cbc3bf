"""Atomic result files and output paths that stay inside --out.

Every result is written to a temporary file in the same folder and renamed into
place, so an interrupted run never leaves a half-written CSV/JSON/PNG behind.
"""

from __future__ import annotations

import csv
import fnmatch
import hashlib
import io as _io
import json
import math
import os
import shutil
import tempfile
import tomllib
import zipfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterable, Mapping, Sequence

import numpy as np
from pydantic import BaseModel

from .errors import InputError
from .limits import check as check_bound


def out_dir(path: str | os.PathLike) -> Path:
    """Create (if needed) and return the output folder; it must be a folder we can write in."""
    p = Path(path).expanduser().resolve()
    if p.exists() and not p.is_dir():
        raise InputError("--out", str(path), "must be a folder, not a file")
    try:
        p.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=p).close()
    except OSError as exc:
        raise InputError("--out", str(path), f"must be a folder that can be created and written "
                                            f"({exc.strerror or exc})") from None
    return p


#: The file by which a run owns its output folder: the case hash of what ran there.
RUN_MARKER = ".pbfwindow-run.json"


def case_hash(data) -> str:
    """A hash (16 hex digits) of a case as plain data (records by their model_dump)."""
    return hashlib.sha256(json.dumps(_jsonable(data), sort_keys=True, default=str).encode()).hexdigest()[:16]


def claim_out_dir(path, chash: str, *, overwrite: bool = False, results: Sequence[str] = (),
                  keep: Sequence[str] = (), command: str = "") -> tuple[Path, bool]:
    """The output folder of a run of the case with hash `chash`: (folder, same case).

    A run owns its folder: a folder that holds this case (its RUN_MARKER says so) is taken
    as it is, to resume; a folder that holds another case (or, without a marker, any of
    `results`) is refused, unless `overwrite`: then it is cleared first (all of a marked
    folder but the `keep` paths, e.g. a point store keyed by content, "*/points" patterns
    allowed; only the `results` of an unmarked one), so stale results never stand beside new
    ones.  The marker is written before the run starts.
    """
    root = out_dir(path)
    old, found = _refuse_other_case(root, path, chash, overwrite, results)
    if old is not None and old.get("case_hash") == chash:
        return root, True
    if old is not None:            # a marked folder: everything but the kept paths
        _clear(root, keep)
    else:                          # an unmarked one: only its results (their kept paths stay)
        for q in found:
            _remove_unless_kept(q, keep)
    write_json(root / RUN_MARKER, {"case_hash": chash, "command": command})
    return root, False


def check_out_dir(path, chash: str, *, overwrite: bool = False, results: Sequence[str] = ()) -> None:
    """Refuse what claim_out_dir would refuse, touching nothing (a run checks its folder,
    builds and checks its case, and only then claims the folder)."""
    root = Path(path).expanduser().resolve()
    if root.exists() and not root.is_dir():
        raise InputError("--out", str(path), "must be a folder, not a file")
    if root.is_dir():
        _refuse_other_case(root, path, chash, overwrite, results)


def _refuse_other_case(root: Path, path, chash: str, overwrite: bool, results: Sequence[str]):
    """(marker, earlier results) of the folder; InputError if they belong to another case."""
    old = _read_marker(root / RUN_MARKER)
    if old is not None and old.get("case_hash") == chash:
        return old, []
    found = sorted({q for n in results for q in root.glob(n)})
    if (old is not None or found) and not overwrite:
        held = (f"the results of another case ({old.get('case_hash')})" if old is not None
                else f"earlier results {[q.name for q in found]}")
        raise InputError("--out", str(path), f"holds {held}: resume only the same case there, use "
                                             "--overwrite to replace them, or choose another folder")
    return old, found


def _read_marker(marker: Path) -> dict | None:
    if not marker.exists():
        return None
    try:
        d = json.loads(marker.read_text(encoding="utf-8"))
        return d if isinstance(d, dict) else {}
    except (OSError, ValueError):
        return {}


def _clear(folder: Path, keep: Sequence[str]) -> None:
    """Remove everything in folder but the `keep` paths (fnmatch patterns, "a/b" descends)."""
    for entry in folder.iterdir():
        _remove_unless_kept(entry, keep)


def _remove_unless_kept(entry: Path, keep: Sequence[str]) -> None:
    """Remove entry (a child of the folder `keep` is relative to) but the kept paths in it."""
    mine = [k.split("/", 1) for k in keep if fnmatch.fnmatch(entry.name, k.split("/", 1)[0])]
    if any(len(k) == 1 for k in mine):
        return
    if mine and entry.is_dir() and not entry.is_symlink():
        _clear(entry, [k[1] for k in mine])
    else:
        _remove(entry)


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p)
    else:
        p.unlink(missing_ok=True)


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
        text = p.read_text(encoding="utf-8-sig")   # a byte-order mark (Excel's UTF-8 CSV) is accepted
    except UnicodeDecodeError:
        raise InputError(what, str(path), "is not a UTF-8 text file") from None
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise InputError(what, str(path), f"has no header; needs columns {list(required)}")
    reader = csv.DictReader(lines)
    cols = [c.strip() for c in (reader.fieldnames or [])]
    dup = sorted({c for c in cols if cols.count(c) > 1})
    if dup:
        raise InputError(what, str(path), f"repeats column(s) {dup}; each column must appear once")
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


def npz_headers(path, what: str = "state file") -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """{name: (shape, dtype)} of every array of an npz, read from each member's .npy header
    alone (nothing is decompressed beyond it); refuses members that are not arrays, arrays of
    Python objects (pickles) and a total size beyond the npz_bytes bound (pbfwindow.limits)."""
    p = existing_file(path, what)
    heads, declared = {}, 0
    try:
        with zipfile.ZipFile(p) as zf:
            for info in zf.infolist():
                if not info.filename.endswith(".npy"):
                    raise InputError(what, str(path), f"holds {info.filename!r}, which is not an array")
                declared += info.file_size
                with zf.open(info) as fh:
                    heads[info.filename[:-4]] = _npy_header(fh)
    except (zipfile.BadZipFile, zipfile.LargeZipFile, ValueError, OSError, EOFError) as exc:
        raise InputError(what, str(path), f"is not a readable npz file ({exc})") from None
    for name, (shape, dtype) in heads.items():
        if dtype.hasobject:
            raise InputError(what, str(path), f"array {name!r} holds Python objects; pickles are refused")
    nbytes = sum(math.prod(shape) * dtype.itemsize for shape, dtype in heads.values())
    check_bound("npz_bytes", max(nbytes, declared), what, str(path), "uncompressed arrays")
    return heads


def _npy_header(fh) -> tuple[tuple[int, ...], np.dtype]:
    version = np.lib.format.read_magic(fh)
    if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(fh)
    elif version == (2, 0):
        shape, _, dtype = np.lib.format.read_array_header_2_0(fh)
    else:
        raise ValueError(f"unsupported .npy format version {version}")
    return tuple(int(n) for n in shape), np.dtype(dtype)


def load_npz(path, what: str = "state file") -> dict:
    """The arrays of an npz, its headers checked first (npz_headers); never unpickles."""
    npz_headers(path, what)
    try:
        with np.load(Path(path), allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except Exception as exc:  # corrupt zip, pickled content, ...
        raise InputError(what, str(path), f"is not a readable npz file ({exc})") from None
