"""Takes: recorded or imported motion as one `.npz` file (documented in docs/takes.md).

A take is either joint angles over frames (typed by class, like a script) or point
positions over frames (markers or joint points). Missing samples are NaN, so nothing is
invented on import; whoever plays a take decides how to fill its gaps. Files are plain
numpy archives (no pickles), readable from any language with an npz reader.
"""

from __future__ import annotations

import tokenize
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from marionette_lang.core.inputs import InputError, open_input
from marionette_lang.core.outputs import write_atomic

FORMAT = "marionette-take"
VERSION = 1
KINDS = ("angles", "points")
MAX_FRAMES = 10_000_000
MAX_CHANNELS = 100_000  # angle triples or points per frame
MAX_SAMPLES = 200_000_000  # frames x channels x 3 values, checked before anything is read


class TakeError(ValueError):
    """A take file that cannot be used; the message names the file and the problem."""


@dataclass(frozen=True, eq=False)
class Take:
    """One take. `names` are segment names (angles) or point names (points), in array order.

    angles: `angles` (F, S, 3) radians in SPEC section 5's convention, `root_at` (F, 3)
    metres. points: `points` (F, P, 3) metres in the take's own world frame (+Z up).
    """

    kind: str
    fps: float
    names: tuple[str, ...]
    class_name: str = ""  # "" for an untyped take (markers from a C3D file)
    angles: np.ndarray | None = None
    root_at: np.ndarray | None = None
    points: np.ndarray | None = None
    source: str = ""  # where the motion came from, for people reading the file
    meta: dict[str, str] = field(default_factory=dict)

    @property
    def frame_count(self) -> int:
        data = self.angles if self.kind == "angles" else self.points
        assert data is not None
        return int(data.shape[0])


def save_take(path: Path, take: Take) -> None:
    """Write atomically: a temporary file in the same folder, renamed into place."""
    _validate(take, str(path))
    arrays: dict[str, np.ndarray] = {
        "format": np.array(FORMAT),
        "version": np.array(VERSION),
        "kind": np.array(take.kind),
        "fps": np.array(float(take.fps)),
        "names": np.array(take.names, dtype=np.str_),
        "class": np.array(take.class_name),
        "source": np.array(take.source),
        "meta_keys": np.array(sorted(take.meta), dtype=np.str_),
        "meta_values": np.array([take.meta[k] for k in sorted(take.meta)], dtype=np.str_),
    }
    if take.kind == "angles":
        assert take.angles is not None and take.root_at is not None
        arrays["angles"] = np.ascontiguousarray(take.angles, dtype=np.float64)
        arrays["root_at"] = np.ascontiguousarray(take.root_at, dtype=np.float64)
    else:
        assert take.points is not None
        arrays["points"] = np.ascontiguousarray(take.points, dtype=np.float64)
    write_atomic(Path(path), lambda handle: np.savez_compressed(handle, **arrays))


def load_take(path: Path) -> Take:
    """Read and check a take; every problem is a TakeError naming the file.

    The file must be a regular file of at most MAX_TAKE_BYTES (core.inputs). Every member's .npy
    header is read and checked against SCHEMA (dtype, shape, declared size, and that the member
    holds that many bytes) before any array is read, so a hostile file costs no more memory than
    the limits allow, and no member is read that is not wanted."""
    where = str(path)
    try:
        handle = open_input(path, MAX_TAKE_BYTES)
    except InputError as exc:
        raise TakeError(f"{where}: {'no such take file' if exc.reason == 'no such file' else exc.reason}") from None
    with handle:
        try:
            archive = zipfile.ZipFile(handle)
        except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
            raise TakeError(f"{where}: not a take file (not a numpy .npz archive: {exc})") from None
        with archive:
            headers = _headers(archive, where)
            values = _read_members(archive, headers, where)
    take = _take(values, where)
    _validate(take, where)
    return take


# Each member a take may hold: the dtype kinds allowed, the number of dimensions, and a cap on
# its declared size in bytes. Text is numpy's fixed-width unicode ("U"); numbers may be stored
# as floats or integers by other writers. Other members are allowed and never read.
_NUMBER = "iuf"
MAX_TEXT_BYTES = 1 << 26  # one text member: 64 MB of UTF-32
MAX_TAKE_BYTES = 1 << 32  # the .npz file itself
MAX_MEMBERS = 256
SCHEMA: dict[str, tuple[str, int, int]] = {
    "format": ("U", 0, MAX_TEXT_BYTES), "kind": ("U", 0, MAX_TEXT_BYTES), "class": ("U", 0, MAX_TEXT_BYTES),
    "source": ("U", 0, MAX_TEXT_BYTES), "version": ("iu", 0, 8), "fps": (_NUMBER, 0, 8),
    "names": ("U", 1, MAX_TEXT_BYTES), "meta_keys": ("U", 1, MAX_TEXT_BYTES), "meta_values": ("U", 1, MAX_TEXT_BYTES),
    "angles": (_NUMBER, 3, MAX_SAMPLES * 8), "root_at": (_NUMBER, 2, MAX_SAMPLES * 8),
    "points": (_NUMBER, 3, MAX_SAMPLES * 8),
}
_KIND_WORDS = {"U": "text", "iu": "an integer", _NUMBER: "a number"}


# What reading a damaged member raises: zip and zlib errors, and from numpy's .npy header parser
# (a Python literal) ValueError or SyntaxError, TypeError for a dtype that is not one, and, once it
# falls back to tokenizing a version 1 or 2 header, tokenize.TokenError ("EOF in multi-line
# statement" for a flipped brace), which is none of those.
_NPY_HEADER_ERRORS = (ValueError, OSError, EOFError, zipfile.BadZipFile, zlib.error, SyntaxError, TypeError,
                      tokenize.TokenError)


def _why(exc: BaseException) -> str:
    """An exception's message for a diagnostic; TokenError's is a tuple (message, position)."""
    if isinstance(exc, tokenize.TokenError) and exc.args:
        return f"{exc.args[0]} in its header"
    return str(exc)


@dataclass(frozen=True)
class _Header:
    info: zipfile.ZipInfo
    dtype: np.dtype
    shape: tuple[int, ...]


def _headers(archive: zipfile.ZipFile, where: str) -> dict[str, _Header]:
    """Every member's .npy header, checked; nothing but headers is read."""
    members = archive.infolist()
    if len(members) > MAX_MEMBERS:
        raise TakeError(f"{where}: not a take file ({len(members):,} members, more than {MAX_MEMBERS})")
    out: dict[str, _Header] = {}
    for info in members:
        if not info.filename.endswith(".npy"):
            raise TakeError(f"{where}: not a take file (member '{info.filename}' is not a .npy array)")
        key = info.filename[:-4]
        try:
            with archive.open(info) as member:
                major, minor = np.lib.format.read_magic(member)
                if (major, minor) not in ((1, 0), (2, 0)):
                    raise ValueError(f".npy format version {major}.{minor} is not supported")
                reader = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
                shape, _, dtype = reader(member)
                offset = member.tell()
        except _NPY_HEADER_ERRORS as exc:
            raise TakeError(f"{where}: member '{key}' is not a readable .npy array ({_why(exc)})") from None
        if dtype.hasobject or dtype.names is not None or dtype.subdtype is not None:
            raise TakeError(f"{where}: '{key}' holds {dtype} values; a take holds only numbers and text")
        count = 1
        for n in shape:
            count *= int(n)
        size = count * dtype.itemsize
        rule = SCHEMA.get(key)
        if rule is not None:
            kinds, ndim, cap = rule
            if dtype.kind not in kinds:
                raise TakeError(f"{where}: '{key}' must be {_KIND_WORDS.get(kinds, 'numbers')}, not {dtype} values")
            if len(shape) != ndim:
                what = "one value" if ndim == 0 else f"an array of {ndim} dimension{'s' * (ndim != 1)}"
                raise TakeError(f"{where}: '{key}' must be {what}, not of shape {shape}")
            if key in ("angles", "root_at", "points") and count > MAX_SAMPLES:
                raise TakeError(f"{where}: '{key}' holds {count:,} values, more than the limit of {MAX_SAMPLES:,}")
            if key == "names" and count > MAX_CHANNELS:
                raise TakeError(f"{where}: 'names' holds {count:,} names, more than the limit of {MAX_CHANNELS:,}")
            if size > cap:
                raise TakeError(f"{where}: '{key}' declares {size:,} bytes, more than the limit of {cap:,}")
        elif size > MAX_SAMPLES * 8:
            raise TakeError(f"{where}: '{key}' declares {size:,} bytes, more than the limit of {MAX_SAMPLES * 8:,}")
        if info.file_size < offset + size:
            raise TakeError(f"{where}: '{key}' is cut short: it declares {shape} {dtype} values ({size:,} bytes) "
                            f"but holds {max(info.file_size - offset, 0):,}")
        out[key] = _Header(info, dtype, tuple(int(n) for n in shape))
    return out


def _read_members(archive: zipfile.ZipFile, headers: dict[str, _Header], where: str) -> dict[str, np.ndarray]:
    """The members a take uses, read now that their headers are known to be within the limits."""
    values: dict[str, np.ndarray] = {}
    for key, header in headers.items():
        if key not in SCHEMA:
            continue
        try:
            with archive.open(header.info) as member:
                values[key] = np.lib.format.read_array(member, allow_pickle=False)
        except _NPY_HEADER_ERRORS as exc:  # read_array parses the header again
            raise TakeError(f"{where}: member '{key}' cannot be read ({_why(exc)})") from None
    return values


def _take(values: dict[str, np.ndarray], where: str) -> Take:
    """The Take the checked members make; their dtypes and dimensions are known (SCHEMA)."""
    if "format" not in values or str(values["format"]) != FORMAT:
        raise TakeError(f"{where}: not a take file (no 'format' = '{FORMAT}' entry)")
    version = int(values["version"]) if "version" in values else -1
    if version != VERSION:
        raise TakeError(f"{where}: take format version {version} is not supported (this is version {VERSION})")
    kind = str(values["kind"]) if "kind" in values else ""
    if kind not in KINDS:
        raise TakeError(f"{where}: unknown take kind '{kind}' (expected angles or points)")
    for key in (("angles", "root_at") if kind == "angles" else ("points",)) + ("fps", "names"):
        if key not in values:
            raise TakeError(f"{where}: an {kind} take needs a '{key}' array")

    def text(key: str) -> str:
        return str(values[key]) if key in values else ""

    def floats(key: str) -> np.ndarray | None:
        return values[key].astype(np.float64) if key in values and key in (
            ("angles", "root_at") if kind == "angles" else ("points",)) else None

    meta_keys = [str(k) for k in values.get("meta_keys", ())]
    meta_values = [str(v) for v in values.get("meta_values", ())]
    return Take(kind=kind, fps=float(values["fps"]), names=tuple(str(n) for n in values["names"]),
                class_name=text("class"), angles=floats("angles"), root_at=floats("root_at"),
                points=floats("points"), source=text("source"), meta=dict(zip(meta_keys, meta_values, strict=False)))


def _validate(take: Take, where: str) -> None:
    if take.kind not in KINDS:
        raise TakeError(f"{where}: unknown take kind '{take.kind}'")
    if not (np.isfinite(take.fps) and 0 < take.fps <= 100_000):
        raise TakeError(f"{where}: frame rate {take.fps} is not a positive rate up to 100000 fps")
    data = take.angles if take.kind == "angles" else take.points
    if data is None or data.ndim != 3 or data.shape[2] != 3:
        raise TakeError(f"{where}: {take.kind} must be an array of frames x {len(take.names)} x 3")
    frames, channels = data.shape[:2]
    if frames < 1 or frames > MAX_FRAMES:
        raise TakeError(f"{where}: {frames:,} frames is outside 1..{MAX_FRAMES:,}")
    if channels != len(take.names) or channels > MAX_CHANNELS:
        raise TakeError(f"{where}: {channels} {take.kind} per frame but {len(take.names)} names")
    if len(set(take.names)) != len(take.names):
        raise TakeError(f"{where}: names repeat")
    if np.isinf(data).any():
        f = int(np.argwhere(np.isinf(data))[0][0])
        raise TakeError(f"{where}: frame {f} holds an infinite value (missing samples are NaN)")
    if take.kind == "angles":
        root = take.root_at
        if root is None or root.shape != (frames, 3):
            raise TakeError(f"{where}: root_at must be an array of {frames} frames x 3")
        if np.isinf(root).any():
            f = int(np.argwhere(np.isinf(root))[0][0])
            raise TakeError(f"{where}: frame {f} holds an infinite root translation")
