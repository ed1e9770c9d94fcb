"""Atomic file writes: every file wbm writes appears whole or not at all.

Each writer fills a temp file in the destination's folder (same filesystem, so
`os.replace` is atomic) and renames it over the destination.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import pathlib
import re
import tempfile
from typing import Any, Iterator, Mapping

import numpy as np

from wbm.errors import UsageError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = "") -> Iterator[pathlib.Path]:
    """Yield a temp path next to `path`; on success rename it to `path`, else delete it.

    `suffix` keeps an extension for writers that insist on one (e.g. `savefig`). An OSError
    about the temp file (a read-only folder, a full disk) is raised naming `path`, the file
    the user asked for, not the hidden temp name.
    """
    path = check_file_target(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or ".tmp", dir=path.parent)
        os.close(fd)
        tmp = pathlib.Path(tmp_name)
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the usual permissions
        os.replace(tmp, path)
    except OSError as err:
        if not _names_temp(err, path):
            raise
        raise type(err)(err.errno, err.strerror, str(path)) from None
    finally:
        if tmp is not None and tmp.exists():
            tmp.unlink()


def _names_temp(err: OSError, path: pathlib.Path) -> bool:
    """Whether `err` names a temp file of `path` (`.<name>.<random><suffix>` beside it)."""
    names = (err.filename, getattr(err, "filename2", None))
    return any(n is not None and pathlib.Path(n).name.startswith(f".{path.name}.") for n in names)


def check_file_target(path: str | os.PathLike) -> pathlib.Path:
    """`path`, unless it names an existing folder (or lies under a file): the OSError names `path`
    itself, not the temp file the rename would have failed on."""
    path = pathlib.Path(path)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder; give the path of a file to write", str(path))
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise NotADirectoryError(errno.ENOTDIR, f"{parent} is a file, not a folder", str(path))
            break
    return path


def check_output_file(path: str | os.PathLike, suffixes: tuple[str, ...] = (), option: str = "--out") -> pathlib.Path:
    """`path` as a file the command will be able to write, checked before any work.

    Refuses (naming `path`): a suffix not in `suffixes` (when given; `.npz` for a plan), an
    existing folder, a path under a file, and a folder the user cannot write (permissions, a
    read-only file system). Creates nothing.
    """
    path = check_file_target(path)  # first: a folder named as the output is named as such
    if suffixes and path.suffix.lower() not in suffixes:
        want = " or ".join(suffixes)
        raise UsageError(f"{option} {path}: the file is written as {want}; give a path ending in {want}")
    _check_writable(path.parent, path)
    return path


def check_output_folder(path: str | os.PathLike) -> pathlib.Path:
    """`path` as a folder the command will be able to create or write into, checked before any work."""
    path = pathlib.Path(path)
    if path.exists() and not path.is_dir():
        raise NotADirectoryError(errno.ENOTDIR, "is a file; give a folder for the outputs", str(path))
    _check_writable(path, path)
    return path


def _check_writable(folder: pathlib.Path, named: pathlib.Path) -> None:
    """The nearest existing folder at or above `folder` accepts new entries; the error names `named`."""
    for existing in (folder, *folder.parents):
        if existing.exists():
            if existing.is_dir() and not os.access(existing, os.W_OK | os.X_OK):
                err = errno.EROFS if _read_only_mount(existing) else errno.EACCES
                raise PermissionError(err, f"cannot write here ({existing}: {os.strerror(err)})", str(named))
            return


def _read_only_mount(folder: pathlib.Path) -> bool:
    try:
        return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
    except OSError:
        return False


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | os.PathLike, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def atomic_savez(path: str | os.PathLike, arrays: Mapping[str, Any], compressed: bool = True) -> pathlib.Path:
    """Write `arrays` as an npz at `path` atomically (the one npz writer of wbm); returns `path`.

    Values must be plain arrays: an object array (a pickle inside the file) is refused naming its field.
    """
    clean = {k: np.asarray(v) for k, v in arrays.items()}
    for k, v in clean.items():
        if v.dtype == object:
            raise TypeError(f"{path}: field '{k}' has dtype object; store strings as str arrays or JSON")
    with atomic_path(path, suffix=".npz") as tmp, open(tmp, "wb") as f:
        (np.savez_compressed if compressed else np.savez)(f, **clean)
    return pathlib.Path(path)


# What each wbm file format holds, for messages that name what a file is and what was wanted.
FILE_KINDS = {
    "wbm.demo": "a demo",
    "wbm.motion": "a G1 motion",
    "wbm.plan": "a plan",
    "wbm.hand_ref": "a hand reference",
    "wbm.hand_traj": "a hand trajectory",
    "wbm.rollout": "a rollout",
    "wbm.rl.checkpoint": "a policy checkpoint",
    "wbm.inpaint": "an inpainting-planner checkpoint",
    "wbm.motion_library": "a motion library index",
}
# Files that are not npz, told apart by their suffix, and what to do with them.
OTHER_KINDS = {
    ".csv": "a CSV (a LAFAN1 / BONES-SEED G1 motion converts with `wbm data import-motion`; a hand trajectory plans with `wbm plan`)",
    ".json": "a JSON file",
    ".md": "a text file",
    ".txt": "a text file",
    ".safetensors": "a weights file (pass its checkpoint folder)",
    ".onnx": "an ONNX policy",
}


def describe_format(fmt: str) -> str:
    """`a hand reference (format wbm.hand_ref)` for `wbm.hand_ref`; unknown formats by their name."""
    kind = FILE_KINDS.get(fmt)
    return f"{kind} (format {fmt})" if kind else f"a file whose field 'format' is {fmt!r}"


def _wanted(expected: tuple[str, ...]) -> str:
    return " or ".join(describe_format(f) for f in expected)


def npz_format(
    path: str | os.PathLike, expected: str | tuple[str, ...], error: type[Exception] = ValueError, wanted: str | None = None
) -> str:
    """The `format` field of a pickle-free npz, which must be one of `expected`.

    Read before anything else, so a file of another kind is named as what it is ("this is
    a hand reference (format wbm.hand_ref), not a demo (format wbm.demo)") instead of
    failing on fields it lacks. Raises `error` naming the file; `wanted` words what was
    expected (default: the kinds of `expected`).
    """
    return _npz_format_and(path, expected, error, wanted, read_all=False)[0]


def _npz_format_and(path, expected, error, wanted, read_all: bool) -> tuple[str, dict[str, np.ndarray]]:
    """`npz_format`'s checks, and with `read_all` every array of the npz from the same opening (a second
    `np.load` read the zip directory again: ~0.5 ms of a demo's ~4 ms load)."""
    expected = (expected,) if isinstance(expected, str) else tuple(expected)
    path = pathlib.Path(path)
    wanted = wanted or _wanted(expected)
    if path.is_dir():
        raise error(f"{path}: is a folder, not {wanted}")
    if not path.is_file():
        raise error(f"{path}: no such file")
    with open(path, "rb") as f:
        magic = f.read(4)
    if not magic:  # as the CSV readers say of an empty file
        raise error(f"{path}: empty file, not {wanted}")
    if magic != b"PK\x03\x04":  # every npz is a zip archive
        other = OTHER_KINDS.get(path.suffix.lower(), "not an npz file")
        raise error(f"{path}: {other}, not {wanted}")
    arrays: dict[str, np.ndarray] = {}
    try:
        z = np.load(path, allow_pickle=False)
    except Exception as e:  # zipfile.BadZipFile, EOFError, a cut file ...
        raise error(f"{path}: not a readable npz file ({type(e).__name__}: {e})") from None
    with z:
        try:
            if "format" not in z.files:
                raise error(f"{path}: an npz whose field 'format' is missing, not {wanted}")
            fmt = _read_plain_npy(z, "format")
        except error:
            raise
        except ValueError:  # an object array needs pickles; wbm never reads them
            raise error(f"{path}: its field 'format' is an object array, which wbm does not read") from None
        except Exception as e:  # a member cut short ...
            raise error(f"{path}: not a readable npz file ({type(e).__name__}: {e})") from None
        fmt_array = fmt
        fmt = str(fmt[()]) if fmt.shape == () and fmt.dtype.kind == "U" else repr(fmt)
        if fmt not in expected:
            raise error(f"{path}: this is {describe_format(fmt)}, not {wanted}")
        for k in z.files if read_all else ():
            try:
                arrays[k] = fmt_array if k == "format" else _read_plain_npy(z, k)
            except ValueError:  # an object array needs pickles; wbm never reads them
                raise error(f"{path}: field '{k}' holds object arrays, which wbm does not read") from None
            except Exception as e:  # a member cut short ...
                raise error(f"{path}: field '{k}' is not readable ({type(e).__name__}: {e})") from None
    return fmt, arrays


_PLAIN_NPY_HEADER = re.compile(
    r"\{'descr': '([<>|=]?[a-zA-Z]\d*)', 'fortran_order': (False|True), 'shape': \(([\d, ]*)\), \}")
"""The header `np.save` writes (`np.lib.format`), e.g.
`{'descr': '<f8', 'fortran_order': False, 'shape': (199, 2, 3), }`."""


def _read_plain_npy(z, key: str) -> np.ndarray:
    """`z[key]` of an open `np.load` npz, the array's header read by a regular expression instead of numpy's
    `ast.literal_eval` and one read of the member (a shipped demo and its Dex3 reference, ~19 arrays each:
    13.3 -> 8.9 ms CPU, load ~3.5); any other header, an object dtype or a short member goes to numpy's reader
    (and its errors). The arrays are equal to `z[key]`'s (dtype, shape, memory order, writable)."""
    try:
        raw = z.zip.read(key + ".npy")
    except KeyError:  # a member without the .npy suffix
        return z[key]
    if raw[:6] != b"\x93NUMPY" or raw[6] not in (1, 2, 3):
        return z[key]
    start = 10 if raw[6] == 1 else 12
    end = start + int.from_bytes(raw[8:start], "little")
    m = _PLAIN_NPY_HEADER.fullmatch(raw[start:end].decode("latin1").strip())
    if m is None:
        return z[key]
    dtype = np.dtype(m.group(1))
    shape = tuple(int(v) for v in m.group(3).replace(",", " ").split())
    count = math.prod(shape)
    if dtype.hasobject or dtype.itemsize == 0 or len(raw) - end != count * dtype.itemsize:
        return z[key]
    order = "F" if m.group(2) == "True" else "C"
    return np.frombuffer(raw, dtype=dtype, count=count, offset=end).reshape(shape, order=order).copy(order="K")


def read_npz_of_format(
    path: str | os.PathLike, expected: str | tuple[str, ...], error: type[Exception] = ValueError
) -> dict[str, np.ndarray]:
    """The arrays of a pickle-free npz whose `format` field is one of `expected` (checked
    first, by `npz_format`). Raises `error` naming the file."""
    return _npz_format_and(path, expected, error, None, read_all=True)[1]

