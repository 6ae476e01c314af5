"""Camera pixel formats to the 8-bit BGR images the tracker reads.

:func:`to_bgr8` converts the buffer of a GenICam camera, named by its PFNC pixel
format (``"BayerRG12"``, ``"Mono16"``, ``"RGB8"``, ...), into a ``(height, width, 3)``
``uint8`` BGR image.  Samples of more than 8 bits are scaled by the format's bit depth
(a 12-bit 4095 becomes 255, a 16-bit 256 becomes 1), never wrapped modulo 256.
Bit-packed formats (``...p``, ``...Packed``) and every other format are refused with
one error naming the format.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["SUPPORTED_FORMATS", "to_bgr8"]

#: Bit depths of the supported Mono and Bayer formats.
_DEPTHS = (8, 10, 12, 14, 16)

#: Bayer mosaics by their GenICam name: the colours of the first two pixels of row 0.
#: OpenCV names a mosaic by the second and third pixels of row 1 instead, so GenICam
#: ``RG`` (R G / G B) is OpenCV ``BG``; tests/test_camera.py checks the colours.
_BAYER_OPENCV = {"RG": "COLOR_BayerBG2BGR", "GR": "COLOR_BayerGB2BGR",
                 "BG": "COLOR_BayerRG2BGR", "GB": "COLOR_BayerGR2BGR"}

#: Every pixel format :func:`to_bgr8` accepts.
SUPPORTED_FORMATS = (
    *(f"Mono{d}" for d in _DEPTHS),
    *(f"Bayer{p}{d}" for p in _BAYER_OPENCV for d in _DEPTHS),
    "RGB8",
    "BGR8",
)

_MOSAIC = re.compile(r"(Mono|Bayer(?:RG|GR|BG|GB))(\d+)(p|Packed)?")


def to_bgr8(data: NDArray[Any], pixel_format: str) -> NDArray[np.uint8]:
    """Convert a camera buffer to an 8-bit BGR image.

    Parameters
    ----------
    data : numpy.ndarray
        The samples: ``(height, width)`` or ``(height, width, 1)`` for Mono and Bayer
        formats, ``(height, width, 3)`` for RGB8/BGR8; ``uint8`` for 8-bit formats,
        ``uint16`` (one sample per element, unpacked) for 10 to 16 bits.
    pixel_format : str
        The PFNC name: ``Mono8/10/12/14/16``, ``BayerRG/GR/BG/GB`` + ``8/10/12/14/16``,
        ``RGB8`` or ``BGR8`` (:data:`SUPPORTED_FORMATS`).

    Returns
    -------
    numpy.ndarray, shape (height, width, 3), uint8
        BGR image; samples above the format's range saturate at 255.

    Raises
    ------
    ValueError
        For a packed or unsupported format, or data of the wrong shape.
    TypeError
        For data whose dtype does not match the format's bit depth.
    """
    import cv2

    fmt = pixel_format if isinstance(pixel_format, str) else repr(pixel_format)
    if fmt in ("RGB8", "BGR8"):
        image = _samples(data, fmt, 8, channels=3)
        return np.ascontiguousarray(image[:, :, ::-1] if fmt == "RGB8" else image)
    match = _MOSAIC.fullmatch(fmt)
    if match is None or int(match[2]) not in _DEPTHS:
        raise ValueError(f"pixel_format {fmt!r} is not supported; supported: "
                         f"{', '.join(SUPPORTED_FORMATS)}")
    kind, depth, packed = match[1], int(match[2]), match[3]
    if packed:
        raise ValueError(f"pixel_format {fmt!r} is bit-packed, which is not supported: set "
                         f"the camera's PixelFormat to {kind}{depth} (unpacked)")
    plane = _samples(data, fmt, depth, channels=1)[:, :, 0]
    if kind == "Mono":
        return np.asarray(cv2.cvtColor(plane, cv2.COLOR_GRAY2BGR), dtype=np.uint8)
    code = getattr(cv2, _BAYER_OPENCV[kind.removeprefix("Bayer")])
    return np.asarray(cv2.cvtColor(plane, code), dtype=np.uint8)


def _samples(data: NDArray[Any], fmt: str, depth: int, channels: int) -> NDArray[np.uint8]:
    """Check the shape and dtype of a buffer and scale it to 8 bits, ``(h, w, channels)``."""
    if not isinstance(data, np.ndarray):
        raise TypeError(f"data must be a numpy array, got {type(data).__name__}")
    image = data[:, :, None] if data.ndim == 2 else data
    if image.ndim != 3 or image.shape[2] != channels or 0 in image.shape:
        want = "(height, width, 3)" if channels == 3 else "(height, width) or (height, width, 1)"
        raise ValueError(f"data for {fmt} must have shape {want}, got {data.shape}")
    dtype = np.uint8 if depth == 8 else np.uint16
    if image.dtype != dtype:
        raise TypeError(f"data for {fmt} must be {np.dtype(dtype).name}, got {image.dtype}")
    if depth == 8:
        return np.ascontiguousarray(image)
    scaled = np.minimum(image >> np.uint16(depth - 8), 255)
    return np.ascontiguousarray(scaled, dtype=np.uint8)
