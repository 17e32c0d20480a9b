"""The sRGB transfer function (IEC 61966-2-1), both ways.

Every colour the view draws is given to OpenGL sRGB-encoded (the framebuffer is displayed as
is); the cloud's colours are linear (USD's displayColor), so they are encoded on the way in,
and `.exr` frames are decoded back to linear on the way out.
"""

from __future__ import annotations

import numpy as np


def srgb_to_linear(encoded: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in 0..1 -> linear light, float32."""
    c = np.asarray(encoded, dtype=np.float32)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(np.float32)


def linear_to_srgb(linear: np.ndarray) -> np.ndarray:
    """Linear light (clipped to 0..1) -> sRGB-encoded values in 0..1, float64."""
    c = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, c * 12.92, 1.055 * c ** (1 / 2.4) - 0.055)


def to_bytes(encoded: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in 0..1 -> uint8, rounded."""
    return np.round(np.clip(encoded, 0.0, 1.0) * 255.0).astype(np.uint8)



LUT_SIZE = 16384  # linear steps of `srgb_lut`: under half an 8-bit level apart, even in the darks


def srgb_lut(size: int = LUT_SIZE) -> np.ndarray:
    """(size,) uint8: the sRGB byte of linear value i / (size - 1), for encoding many colours at once."""
    return to_bytes(linear_to_srgb(np.arange(size, dtype=np.float64) / (size - 1)))
