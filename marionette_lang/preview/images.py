"""Writing rendered frames with OpenImageIO: formats by extension, colour encoding, atomic files.

The renderer hands over sRGB-encoded 8-bit pixels (what the OpenGL framebuffer holds: every
colour the view draws is given in sRGB, and the cloud's linear colours are encoded on the
way in). `.png`, `.tif` and `.jpg` store those bytes as they are; `.exr` stores linear
float32, decoded from them with the exact sRGB transfer function, so an EXR pixel of a cloud
point holds that point's linear `displayColor` (to 8-bit precision).
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import OpenImageIO as oiio

from marionette_lang.core.outputs import temp_prefix, usual_mode
from marionette_lang.preview.colour import srgb_to_linear


@dataclass(frozen=True)
class Format:
    name: str  # OIIO's format name
    linear: bool  # True: float32 linear; False: uint8 sRGB
    colour_space: str  # written as oiio:ColorSpace
    settings: tuple[tuple[str, object], ...] = ()


SRGB, LINEAR = "srgb_rec709_scene", "lin_rec709_scene"
FORMATS: dict[str, Format] = {
    ".png": Format("png", False, SRGB),
    ".tif": Format("tiff", False, SRGB, (("compression", "zip"),)),
    ".tiff": Format("tiff", False, SRGB, (("compression", "zip"),)),
    ".jpg": Format("jpeg", False, SRGB, (("Compression", "jpeg:95"),)),
    ".jpeg": Format("jpeg", False, SRGB, (("Compression", "jpeg:95"),)),
    ".exr": Format("openexr", True, LINEAR, (("compression", "zip"),)),
}


def image_format(path: str | Path) -> Format | None:
    return FORMATS.get(Path(path).suffix.lower())


def encode_pixels(rgb: np.ndarray, fmt: Format) -> np.ndarray:
    """(H, W, 3) uint8 sRGB pixels -> the array this format stores."""
    if fmt.linear:
        return srgb_to_linear(rgb.astype(np.float32) / 255.0)
    return np.ascontiguousarray(rgb, dtype=np.uint8)


class ImageWriteError(Exception):
    """OpenImageIO or the file system refused to write an image; the message says why."""


def write_image(path: str | Path, rgb: np.ndarray, metadata: dict[str, object] | None = None) -> None:
    """Write (H, W, 3) uint8 sRGB pixels to `path`, in the format its extension names.

    The image goes to a temporary file in the same folder first (`.NAME.PID.X.tmp.EXT`, see
    core.outputs) and is renamed over `path` only once complete, so a failure, Ctrl-C or SIGTERM
    never leaves a half-written image behind.
    """
    path = Path(path)
    fmt = image_format(path)
    if fmt is None:
        raise ImageWriteError(f"unsupported extension `{path.suffix}`")
    pixels = encode_pixels(rgb, fmt)
    height, width, channels = pixels.shape
    spec = oiio.ImageSpec(width, height, channels, oiio.FLOAT if fmt.linear else oiio.UINT8)
    spec.attribute("oiio:ColorSpace", fmt.colour_space)
    for key, value in fmt.settings:
        spec.attribute(key, value)
    for key, value in (metadata or {}).items():
        spec.attribute(key, value)
    folder = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=temp_prefix(path), suffix=f".tmp{path.suffix}")
    os.close(fd)
    try:
        out = oiio.ImageOutput.create(tmp)
        if out is None:
            raise ImageWriteError(oiio.geterror() or f"no OpenImageIO writer for `{path.suffix}`")
        if not out.open(tmp, spec):
            raise ImageWriteError(out.geterror() or oiio.geterror() or "cannot open the file")
        ok = out.write_image(pixels)
        message = out.geterror() if not ok else ""
        if not out.close() and ok:
            ok, message = False, out.geterror()
        if not ok:
            raise ImageWriteError(message or "the writer failed")
        usual_mode(tmp)  # mkstemp makes 0600; an image is an ordinary file
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
