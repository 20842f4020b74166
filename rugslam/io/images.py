"""sensor_msgs/Image (and CompressedImage) <-> :class:`rugslam.types.Image`.

An Image message is ``height`` rows of ``step`` bytes; each row starts with ``width`` pixels
of the encoding's channels and element type, possibly followed by padding. The encoding
names the layout: the fixed names of sensor_msgs/image_encodings (mono8, rgb8, 16UC1, ...)
and the generic ``<bits><U|S|F>C<channels>`` form.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from rugslam.errors import BagError
from rugslam.io.messages import byte_array, header, msg_class, time_to_ns
from rugslam.types import Image

#: encoding -> (element type, channels), from sensor_msgs/image_encodings.h.
ENCODINGS: dict[str, tuple[np.dtype, int]] = {
    "mono8": (np.dtype(np.uint8), 1),
    "mono16": (np.dtype(np.uint16), 1),
    "rgb8": (np.dtype(np.uint8), 3),
    "bgr8": (np.dtype(np.uint8), 3),
    "rgba8": (np.dtype(np.uint8), 4),
    "bgra8": (np.dtype(np.uint8), 4),
    "rgb16": (np.dtype(np.uint16), 3),
    "bgr16": (np.dtype(np.uint16), 3),
    "rgba16": (np.dtype(np.uint16), 4),
    "bgra16": (np.dtype(np.uint16), 4),
    **{f"bayer_{p}8": (np.dtype(np.uint8), 1) for p in ("rggb", "bggr", "gbrg", "grbg")},
    **{f"bayer_{p}16": (np.dtype(np.uint16), 1) for p in ("rggb", "bggr", "gbrg", "grbg")},
}
_GENERIC = re.compile(r"^(8|16|32|64)([USF])C([1-9]\d*)$")
_KINDS = {"U": "u", "S": "i", "F": "f"}


def encoding_layout(encoding: str) -> tuple[np.dtype, int]:
    """(element dtype, channels) of a ROS image encoding; unknown encodings raise BagError."""
    if encoding in ENCODINGS:
        return ENCODINGS[encoding]
    match = _GENERIC.match(encoding)
    if match is None:
        raise BagError(f"unsupported image encoding {encoding!r}")
    bits, kind, channels = match.groups()
    dtype = np.dtype(f"{_KINDS[kind]}{int(bits) // 8}")
    if dtype.kind == "f" and dtype.itemsize == 1:
        raise BagError(f"unsupported image encoding {encoding!r}")
    return dtype, int(channels)


def image_from_msg(msg: Any) -> Image:
    """Decode a sensor_msgs/Image; (H, W) for one channel, (H, W, C) otherwise, native byte order."""
    dtype, channels = encoding_layout(msg.encoding)
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    row_bytes = width * channels * dtype.itemsize
    if step < row_bytes:
        raise BagError(f"image step {step} < width * pixel size = {row_bytes} for {msg.encoding}")
    data = byte_array(msg.data)
    if data.size < height * step:
        raise BagError(f"image data has {data.size} bytes, expected height * step = {height * step}")
    rows = data[: height * step].reshape(height, step)[:, :row_bytes]
    order = ">" if msg.is_bigendian else "<"
    pixels = np.frombuffer(np.ascontiguousarray(rows).tobytes(), dtype.newbyteorder(order))
    shape = (height, width) if channels == 1 else (height, width, channels)
    return Image(
        stamp_ns=time_to_ns(msg.header.stamp),
        data=pixels.astype(dtype).reshape(shape),
        encoding=msg.encoding,
        frame_id=msg.header.frame_id,
    )


def image_to_msg(image: Image, is_bigendian: bool = False) -> Any:
    """Encode an Image as a sensor_msgs/msg/Image with unpadded rows."""
    dtype, channels = encoding_layout(image.encoding)
    data = np.asarray(image.data)
    if data.ndim not in (2, 3) or (data.shape[2] if data.ndim == 3 else 1) != channels:
        raise BagError(f"{image.encoding} needs {channels} channel(s), got an array of shape {data.shape}")
    if data.dtype != dtype:
        raise BagError(f"{image.encoding} needs {dtype} pixels, got {data.dtype}")
    height, width = data.shape[:2]
    raw = data.astype(dtype.newbyteorder(">" if is_bigendian else "<")).tobytes()
    return msg_class("sensor_msgs/msg/Image")(
        header=header(image.stamp_ns, image.frame_id),
        height=height,
        width=width,
        encoding=image.encoding,
        is_bigendian=int(is_bigendian),
        step=width * channels * dtype.itemsize,
        data=np.frombuffer(raw, np.uint8),
    )


def compressed_image_from_msg(msg: Any) -> Image:
    """Decode a sensor_msgs/CompressedImage (JPEG, PNG, ...) with OpenCV: bgr8, mono8 or 16UC1."""
    import cv2

    pixels = cv2.imdecode(np.asarray(msg.data, np.uint8), cv2.IMREAD_UNCHANGED)
    if pixels is None:
        raise BagError(f"cannot decode compressed image (format {msg.format!r})")
    if pixels.ndim == 2:
        encoding = "mono8" if pixels.dtype == np.uint8 else "16UC1"
    else:
        encoding = "bgr8" if pixels.shape[2] == 3 else "bgra8"
    return Image(time_to_ns(msg.header.stamp), pixels, encoding, msg.header.frame_id)
