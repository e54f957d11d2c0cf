"""Images as the detectors take them: 2-D uint8 grayscale arrays."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from .errors import DetectError


def check_gray_image(image, *, name: str = "image") -> np.ndarray:
    """Validate a grayscale image and return it as a C-contiguous (H, W) uint8 array.

    Raises :class:`DetectError` for anything else: colour or multi-channel arrays, other dtypes,
    empty or too-small images. Conversions are left to the caller on purpose, so that nothing
    silently rescales a float image or drops a channel; :func:`read_gray_image` converts files.
    """
    if not isinstance(image, np.ndarray):
        raise DetectError(f"{name} must be a numpy array (H, W) of dtype uint8, "
                          f"got {type(image).__name__}")
    if image.ndim == 3 and image.shape[2] in (3, 4):
        raise DetectError(f"{name} is a colour image of shape {image.shape}; the detectors take "
                          "grayscale (H, W) uint8: convert with cv2.cvtColor(image, "
                          "cv2.COLOR_BGR2GRAY) or read the file with detect.read_gray_image")
    if image.ndim != 2:
        raise DetectError(f"{name} must be a 2-D grayscale array (H, W), got shape {image.shape}")
    if image.dtype != np.uint8:
        hint = ("scale to 0..255 and convert, e.g. np.clip(image * 255, 0, 255).round()"
                ".astype(np.uint8)" if np.issubdtype(image.dtype, np.floating)
                else "convert it to uint8 (for 16-bit, (image + 128) // 257)")
        raise DetectError(f"{name} must have dtype uint8, got {image.dtype}: {hint}")
    if image.size == 0 or min(image.shape) < 8:
        raise DetectError(f"{name} is empty or too small to hold a tag (shape {image.shape}); "
                          "expected at least 8 x 8 pixels")
    return np.ascontiguousarray(image)


def read_gray_image(path) -> np.ndarray:
    """Read an image file as (H, W) uint8 grayscale.

    Colour files become gray with OpenCV's BGR-to-gray weights (alpha is dropped); 16-bit files
    are rounded to 8 bits. Raises :class:`DetectError` when the file is missing or unreadable.
    """
    path = Path(path)
    if not path.is_file():
        raise DetectError(f"image file {path} does not exist; expected a PNG or other image "
                          "OpenCV can read")
    data = np.fromfile(str(path), dtype=np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise DetectError(f"image file {path} could not be decoded ({data.size} bytes); "
                          "expected a readable PNG/JPEG/TIFF image")
    if image.ndim == 3:
        if image.shape[2] == 4:
            image = image[:, :, :3]
        if image.shape[2] == 3:
            image = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_BGR2GRAY)
        elif image.shape[2] == 1:
            image = image[:, :, 0]
    if image.dtype == np.uint16:
        image = ((image.astype(np.uint32) + 128) // 257).astype(np.uint8)
    elif image.dtype != np.uint8:
        if np.issubdtype(image.dtype, np.floating):
            image = np.clip(np.round(image * 255.0), 0, 255).astype(np.uint8)
        else:
            raise DetectError(f"image file {path} has pixel type {image.dtype}; expected 8- or "
                              "16-bit grayscale or colour")
    return check_gray_image(image, name=str(path))
