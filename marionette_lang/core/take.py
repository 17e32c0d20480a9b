"""Takes: recorded or imported motion as one `.npz` file (documented in docs/takes.md).

A take is either joint angles over frames (typed by class, like a script) or point
positions over frames (markers or joint points). Missing samples are NaN, so nothing is
invented on import; whoever plays a take decides how to fill its gaps. Files are plain
numpy archives (no pickles), readable from any language with an npz reader.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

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
    """Read and check a take; every problem is a TakeError naming the file."""
    where = str(path)
    try:
        archive = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise TakeError(f"{where}: no such take file") from None
    except (OSError, ValueError, zipfile.BadZipFile) as exc:
        raise TakeError(f"{where}: not a take file ({exc})") from None
    with archive:
        keys = set(archive.files)
        if "format" not in keys or str(archive["format"]) != FORMAT:
            raise TakeError(f"{where}: not a take file (no 'format' = '{FORMAT}' entry)")
        version = int(archive["version"]) if "version" in keys else -1
        if version != VERSION:
            raise TakeError(f"{where}: take format version {version} is not supported (this is version {VERSION})")
        kind = str(archive["kind"])
        if kind not in KINDS:
            raise TakeError(f"{where}: unknown take kind '{kind}' (expected angles or points)")
        data_keys = ("angles", "root_at") if kind == "angles" else ("points",)
        for key in data_keys:
            if key not in keys:
                raise TakeError(f"{where}: an {kind} take needs a '{key}' array")
            _check_size(archive, key, where)
        meta_keys = [str(k) for k in archive["meta_keys"]] if "meta_keys" in keys else []
        meta_values = [str(v) for v in archive["meta_values"]] if "meta_values" in keys else []
        take = Take(
            kind=kind,
            fps=float(archive["fps"]),
            names=tuple(str(n) for n in archive["names"]),
            class_name=str(archive["class"]) if "class" in keys else "",
            angles=archive["angles"].astype(np.float64) if kind == "angles" else None,
            root_at=archive["root_at"].astype(np.float64) if kind == "angles" else None,
            points=archive["points"].astype(np.float64) if kind == "points" else None,
            source=str(archive["source"]) if "source" in keys else "",
            meta=dict(zip(meta_keys, meta_values, strict=False)),
        )
    _validate(take, where)
    return take


def _check_size(archive: np.lib.npyio.NpzFile, key: str, where: str) -> None:
    """Read only the array header, so a hostile size is refused before memory is allocated."""
    with archive.zip.open(f"{key}.npy") as handle:
        major, _ = np.lib.format.read_magic(handle)
        reader = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
        shape, _, _ = reader(handle)
    count = int(np.prod(shape, dtype=np.float64)) if shape else 1
    if count > MAX_SAMPLES:
        raise TakeError(f"{where}: '{key}' holds {count:,} values, more than the limit of {MAX_SAMPLES:,}")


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
