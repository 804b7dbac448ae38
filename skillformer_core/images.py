"""Image payload conversions between ROS-style buffers and the core's RGB arrays.

The core works on ``np.ndarray`` uint8 ``(H, W, 3)`` in RGB order (docs/CONTRACTS.md). Sensors deliver
raw buffers (``sensor_msgs/Image``: width, height, encoding, row step, bytes) or compressed blobs
(``sensor_msgs/CompressedImage``: a format string and JPEG/PNG bytes). This module is the single place
where one becomes the other, shared by the bag reader, the exporter and the ROS conversions module, so
offline and live paths decode identically. It knows nothing of ROS message classes.

Every malformed input raises :class:`ImageError` naming what is wrong (unknown encoding, a data length
that does not match ``step * height``, zero size, a row step shorter than a row, NaN in float input),
never a silently wrong frame. ``where`` arguments let a caller prefix the bag/topic/index.

Driver encodings beyond the five plain ones:

* ``passthrough`` (what ``cv_bridge.cv2_to_imgmsg(frame, "passthrough")`` is asked for, e.g. by GelSight's
  own ROS 2 example) and the OpenCV type names cv_bridge writes for it (``8UC1``, ``8UC3``, ``8UC4``) say
  nothing about channel order. The caller declares it per stream (``passthrough=``, one of the plain
  encodings; ``bgr8`` by default, the order of an OpenCV frame) and the buffer is decoded as that.
* YUV 4:2:2 (``yuv422``, ``yuyv``, ``uyvy`` ...), Bayer mosaics, and 16-bit, signed or float images
  (``mono16``, ``16UC1`` depth, ``32FC1`` ...) are refused with a message that says what the stream is
  and what to publish instead: decoding them as colour would give a wrong frame, not an error.
"""

from __future__ import annotations

import re
from typing import Final

import cv2
import numpy as np

from .errors import ImageError

__all__ = [
    "RAW_ENCODINGS",
    "PASSTHROUGH_ENCODINGS",
    "DEFAULT_PASSTHROUGH",
    "resolve_encoding",
    "COMPRESSED_FORMATS",
    "MAX_COMPRESSED_PIXELS",
    "channels_of",
    "compressed_kind",
    "image_from_raw",
    "image_from_compressed",
    "compressed_dimensions",
    "image_to_raw",
    "image_to_compressed",
    "reduction_for",
    "resize",
    "as_rgb_uint8",
]

#: encoding -> number of channels; the only raw encodings the project accepts.
RAW_ENCODINGS: Final[dict[str, int]] = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
#: Encodings without a channel order, decoded as the order the caller declares (``passthrough=``); the
#: value is the channel count the encoding itself fixes (None: the declared encoding's).
PASSTHROUGH_ENCODINGS: Final[dict[str, int | None]] = {"passthrough": None, "8UC1": 1, "8UC3": 3, "8UC4": 4}
#: Channel order assumed for ``passthrough``: cv_bridge hands an OpenCV frame over as it is, in BGR.
DEFAULT_PASSTHROUGH: Final[str] = "bgr8"
_YUV_ENCODINGS: Final[frozenset[str]] = frozenset(
    {"yuv422", "yuv422_yuy2", "yuyv", "uyvy", "yuy2", "nv12", "nv21", "nv24", "i420", "yuv420"})
_OPENCV_TYPE: Final = re.compile(r"^(8|16|32|64)(U|S|F)C(\d+)$")
#: compressed kinds and the cv2.imencode extension of each.
COMPRESSED_FORMATS: Final[dict[str, str]] = {"jpeg": ".jpg", "png": ".png"}
#: Largest frame a JPEG/PNG header may claim (8192 x 8192, well above any wrist camera or GelSight).
#: A corrupt header can claim 30000 x 30000 in a 2 KB payload, and cv2 would allocate and fill
#: gigabytes for it before noticing the data ends; such a frame is refused as corrupt instead.
MAX_COMPRESSED_PIXELS: Final[int] = 8192 * 8192

# cv2 colour conversions from each raw encoding to RGB (None: already RGB).
_TO_RGB: Final[dict[str, int | None]] = {
    "rgb8": None,
    "bgr8": cv2.COLOR_BGR2RGB,
    "rgba8": cv2.COLOR_RGBA2RGB,
    "bgra8": cv2.COLOR_BGRA2RGB,
    "mono8": cv2.COLOR_GRAY2RGB,
}
_FROM_RGB: Final[dict[str, int | None]] = {
    "rgb8": None,
    "bgr8": cv2.COLOR_RGB2BGR,
    "rgba8": cv2.COLOR_RGB2RGBA,
    "bgra8": cv2.COLOR_RGB2BGRA,
    "mono8": cv2.COLOR_RGB2GRAY,
}
# JPEG DCT-domain downscaling (libjpeg "scale_denom"): decoding at 1/2, 1/4, 1/8 skips most of the work.
_REDUCED_FLAGS: Final[dict[int, int]] = {
    1: cv2.IMREAD_COLOR,
    2: cv2.IMREAD_REDUCED_COLOR_2,
    4: cv2.IMREAD_REDUCED_COLOR_4,
    8: cv2.IMREAD_REDUCED_COLOR_8,
}


def _prefix(where: str) -> str:
    return f"{where}: " if where else ""


def _refusal(encoding: str) -> str | None:
    """Why a known driver encoding is not decoded as colour (None: not one of those)."""
    low = encoding.lower()
    if low in _YUV_ENCODINGS:
        return (f"{encoding!r} is packed YUV, which this project does not decode: have the driver publish "
                "rgb8 or bgr8 (realsense-ros: rgb_camera.color_format:=RGB8; usb_cam: pixel_format:=rgb8)")
    if low.startswith("bayer_"):
        return f"{encoding!r} is a raw Bayer mosaic: debayer it first (image_proc) or publish rgb8/bgr8"
    depth = _OPENCV_TYPE.match(encoding)
    if low in ("mono16", "rgb16", "bgr16", "rgba16", "bgra16") or (depth and depth.group(1, 2) != ("8", "U")):
        return (f"{encoding!r} is a 16-bit, signed or float image (a depth or infrared stream?), not an 8-bit "
                "colour image: point the topic at the colour stream (realsense-ros: .../color/image_raw)")
    return None


def resolve_encoding(encoding: str, passthrough: str = DEFAULT_PASSTHROUGH, where: str = "") -> str:
    """The plain encoding (a key of :data:`RAW_ENCODINGS`) a message's ``encoding`` is decoded as.

    Plain encodings are returned as they are; ``passthrough`` and ``8UC1/3/4`` become the declared
    ``passthrough`` order (its 1/3/4-channel sibling when the OpenCV type fixes another channel count).
    Refused and unknown encodings raise :class:`ImageError` saying why and what to do.
    """
    if encoding in RAW_ENCODINGS:
        return encoding
    if encoding in PASSTHROUGH_ENCODINGS:
        if passthrough not in RAW_ENCODINGS:
            raise ImageError(f"{_prefix(where)}passthrough images need a declared channel order, one of "
                             f"{sorted(RAW_ENCODINGS)}; got {passthrough!r}")
        fixed = PASSTHROUGH_ENCODINGS[encoding]
        if fixed is None or fixed == RAW_ENCODINGS[passthrough]:
            return passthrough
        if fixed == 1:
            return "mono8"
        bgr = passthrough.startswith("bgr")
        return ("bgr8" if bgr else "rgb8") if fixed == 3 else ("bgra8" if bgr else "rgba8")
    reason = _refusal(encoding)
    if reason is not None:
        raise ImageError(f"{_prefix(where)}image encoding {reason}")
    raise ImageError(
        f"{_prefix(where)}unknown image encoding {encoding!r} (supported: {sorted(RAW_ENCODINGS)}, and "
        f"{sorted(PASSTHROUGH_ENCODINGS)} decoded in a declared channel order)"
    )


def channels_of(encoding: str, where: str = "", passthrough: str = DEFAULT_PASSTHROUGH) -> int:
    """Channels of a raw ``encoding`` (``passthrough``: of the declared order); :class:`ImageError` if
    the project does not decode it."""
    return RAW_ENCODINGS[resolve_encoding(encoding, passthrough, where)]


def compressed_kind(fmt: str, where: str = "") -> str:
    """``"jpeg"`` or ``"png"`` from a CompressedImage ``format`` field.

    image_transport writes e.g. ``"bgr8; jpeg compressed bgr8"`` or ``"rgb8; png compressed rgb8"``;
    plain ``"jpeg"``/``"jpg"``/``"png"`` are accepted too. compressedDepth and other codecs are refused.
    """
    text = fmt.lower()
    if "compresseddepth" in text.replace(" ", ""):
        raise ImageError(f"{_prefix(where)}compressedDepth format {fmt!r} is not a colour image")
    has_jpeg = "jpeg" in text or "jpg" in text
    has_png = "png" in text
    if has_jpeg == has_png:
        raise ImageError(f"{_prefix(where)}unknown compressed image format {fmt!r} (expected jpeg or png)")
    return "jpeg" if has_jpeg else "png"


def _check_size(width: int, height: int, where: str) -> tuple[int, int]:
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ImageError(f"{_prefix(where)}{name} must be an integer, got {value!r}")
        if value <= 0:
            raise ImageError(f"{_prefix(where)}zero-size image: {name}={value}")
    return int(width), int(height)


def _check_target(size: tuple[int, int] | None, where: str) -> tuple[int, int] | None:
    if size is None:
        return None
    if len(size) != 2:
        raise ImageError(f"{_prefix(where)}size must be (W, H), got {size!r}")
    return _check_size(size[0], size[1], where)


def _to_rgb(image: np.ndarray, encoding: str) -> np.ndarray:
    code = _TO_RGB[encoding]
    if code is None:
        return np.ascontiguousarray(image)
    return cv2.cvtColor(image, code)


def _resize_any(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    w, h = size
    if image.shape[1] == w and image.shape[0] == h:
        return image
    # INTER_AREA: the anti-aliased choice for downsampling, which is what the exporter does.
    return cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)


def image_from_raw(
    data: bytes | bytearray | memoryview | np.ndarray,
    width: int,
    height: int,
    encoding: str,
    step: int | None = None,
    size: tuple[int, int] | None = None,
    where: str = "",
    passthrough: str = DEFAULT_PASSTHROUGH,
) -> np.ndarray:
    """RGB uint8 ``(height, width, 3)`` (or ``(H, W, 3)`` of ``size=(W, H)``) from a raw image buffer.

    ``passthrough`` is the channel order a ``passthrough`` / ``8UCn`` buffer is decoded in.

    ``step`` is the row length in bytes (``None``: tightly packed); row padding beyond
    ``width * channels`` is skipped. With ``size``, the frame is resized before the channel conversion,
    which is the cheap order when downsampling (the colour conversion then touches few pixels).
    The result never aliases ``data``.
    """
    width, height = _check_size(width, height, where)
    target = _check_target(size, where)
    declared = "" if encoding in RAW_ENCODINGS else f" ({encoding!r} decoded as the declared {passthrough!r})"
    encoding = resolve_encoding(encoding, passthrough, where)
    channels = RAW_ENCODINGS[encoding]
    row = width * channels
    if step is None:
        step = row
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)):
        raise ImageError(f"{_prefix(where)}step must be an integer, got {step!r}")
    step = int(step)
    if step < row:
        raise ImageError(
            f"{_prefix(where)}step {step} < width*channels = {width}*{channels} = {row} for {encoding!r}{declared}"
        )
    if isinstance(data, np.ndarray):
        if data.dtype != np.uint8:
            raise ImageError(f"{_prefix(where)}raw image data must be uint8, got dtype {data.dtype}")
        flat = np.ascontiguousarray(data).reshape(-1)
    else:
        flat = np.frombuffer(data, dtype=np.uint8)
    if flat.size != step * height:
        raise ImageError(
            f"{_prefix(where)}data length {flat.size} != step*height = {step}*{height} = {step * height} "
            f"({width}x{height} {encoding!r}){declared}"
        )
    rows = flat.reshape(height, step)[:, :row]  # (H, W*C) view, padding dropped
    if channels == 1:
        image = rows  # (H, W)
    else:
        image = rows.reshape(height, width, channels)  # (H, W, C)
    if target is not None and (target[0] != width or target[1] != height):
        # cv2.resize reads strided views and allocates its output, so nothing aliases `data` after it.
        image = _resize_any(image, target)
    elif _TO_RGB[encoding] is None:
        return image.copy()  # (H, W, 3); the copy detaches the frame from the message buffer
    return _to_rgb(image, encoding)


def compressed_dimensions(data: bytes | bytearray | memoryview | np.ndarray, kind: str) -> tuple[int, int] | None:
    """(W, H) read from a JPEG frame header (SOFn) or the PNG IHDR chunk without decoding; None if absent."""
    buf = memoryview(data).cast("B") if not isinstance(data, np.ndarray) else memoryview(data.reshape(-1))
    n = len(buf)
    if kind == "png":
        # 8-byte signature, then the IHDR chunk: length(4) "IHDR"(4) width(4) height(4), big endian.
        if n >= 24 and bytes(buf[12:16]) == b"IHDR":
            return int.from_bytes(buf[16:20], "big"), int.from_bytes(buf[20:24], "big")
        return None
    if n < 4 or buf[0] != 0xFF or buf[1] != 0xD8:
        return None
    pos = 2
    while pos + 4 <= n:
        if buf[pos] != 0xFF:
            return None
        marker = buf[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker in (0x01, *range(0xD0, 0xD8)):  # standalone markers carry no length
            pos += 2
            continue
        length = (buf[pos + 2] << 8) | buf[pos + 3]
        # SOF0..SOF15 except DHT (C4), JPG (C8) and DAC (CC): precision(1) height(2) width(2) follow.
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            if pos + 9 > n:
                return None
            height = (buf[pos + 5] << 8) | buf[pos + 6]
            width = (buf[pos + 7] << 8) | buf[pos + 8]
            return (width, height) if width and height else None
        if marker == 0xDA:  # start of scan before any SOF: malformed
            return None
        pos += 2 + length
    return None


_PNG_SIGNATURE: Final[bytes] = b"\x89PNG\r\n\x1a\n"


def _payload_kind(buf: np.ndarray) -> str | None:
    """"jpeg" / "png" from the payload's leading signature bytes; None for anything else."""
    head = bytes(buf[:8])
    if head[:2] == b"\xff\xd8":
        return "jpeg"
    if head == _PNG_SIGNATURE:
        return "png"
    return None


def _check_png_chunks(buf: np.ndarray, where: str) -> None:
    """Walk the PNG chunk list (length, type, data, CRC) and refuse a chunk running past the payload.

    cv2's PNG reader spends seconds on a 100-byte payload whose chunk length was corrupted to ~2 GB;
    every chunk length is checked here first (a handful of chunks per frame, so this costs nothing).
    """
    data = buf.tobytes() if isinstance(buf, np.ndarray) else bytes(buf)
    pos, n = len(_PNG_SIGNATURE), len(data)
    while pos + 8 <= n:
        length = int.from_bytes(data[pos:pos + 4], "big")
        kind = data[pos + 4:pos + 8]
        if pos + 12 + length > n:
            raise ImageError(
                f"{_prefix(where)}could not decode {n} bytes as png: chunk {kind!r} at offset {pos} claims "
                f"{length} bytes, only {n - pos - 12} left (truncated or corrupt)"
            )
        pos += 12 + length
        if kind == b"IEND":
            return
    raise ImageError(f"{_prefix(where)}could not decode {n} bytes as png: no IEND chunk (truncated)")


def image_from_compressed(
    data: bytes | bytearray | memoryview | np.ndarray,
    fmt: str,
    reduce: int | None = None,
    size: tuple[int, int] | None = None,
    where: str = "",
) -> np.ndarray:
    """RGB uint8 ``(H, W, 3)`` from JPEG/PNG bytes of a CompressedImage with format string ``fmt``.

    ``size=(W, H)`` resizes the result with INTER_AREA. ``reduce`` in {1, 2, 4, 8} decodes a JPEG at
    1/reduce of its stored resolution, in the DCT domain, which is several times faster; ``None`` (the
    default) picks the largest reduction that still leaves at least ``size`` (1 without ``size``, and
    always 1 for PNG), read from the frame header. The live nodes and the exporter both call this with
    the same ``size``, so their frames agree exactly.

    Refused before cv2 sees them (ImageError): a payload that is neither JPEG nor PNG by its signature,
    a PNG chunk running past the payload, a header claiming more than :data:`MAX_COMPRESSED_PIXELS`.
    """
    kind = compressed_kind(fmt, where)
    if reduce is not None and reduce not in _REDUCED_FLAGS:
        raise ImageError(f"{_prefix(where)}reduce must be one of {sorted(_REDUCED_FLAGS)}, got {reduce!r}")
    target = _check_target(size, where)
    buf = data if isinstance(data, np.ndarray) else np.frombuffer(data, dtype=np.uint8)
    if buf.size == 0:
        raise ImageError(f"{_prefix(where)}empty {kind} payload")
    # cv2 decodes whatever the bytes are (BMP, TIFF, ...), whatever the format string says; judge the
    # payload by its own signature, so the frame-size guard below sees the header cv2 will read.
    actual = _payload_kind(buf)
    if actual is None:
        raise ImageError(
            f"{_prefix(where)}could not decode {buf.size} bytes as {kind} (format {fmt!r}): the payload is "
            f"neither JPEG nor PNG (starts with {bytes(buf[:8]).hex()})"
        )
    if actual == "png":
        _check_png_chunks(buf, where)
    dims = compressed_dimensions(buf, actual)
    if dims is not None and dims[0] * dims[1] > MAX_COMPRESSED_PIXELS:
        raise ImageError(
            f"{_prefix(where)}{actual} header claims a {dims[0]}x{dims[1]} frame in {buf.size} bytes "
            f"(more than {MAX_COMPRESSED_PIXELS} pixels): refused as corrupt"
        )
    if reduce is None:
        reduce = 1
        if target is not None and actual == "jpeg" and dims is not None:
            reduce = reduction_for(dims[0], dims[1], target)
    bgr = cv2.imdecode(buf, _REDUCED_FLAGS[reduce])
    if bgr is None or bgr.size == 0:
        raise ImageError(f"{_prefix(where)}could not decode {buf.size} bytes as {kind} (format {fmt!r})")
    if bgr.ndim == 2:
        bgr = cv2.cvtColor(bgr, cv2.COLOR_GRAY2BGR)
    if target is not None:
        bgr = _resize_any(bgr, target)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)  # (H, W, 3)


def reduction_for(width: int, height: int, size: tuple[int, int]) -> int:
    """Largest JPEG reduction (1, 2, 4, 8) that keeps a ``width x height`` frame at least ``size``."""
    target_w, target_h = size
    best = 1
    for factor in (2, 4, 8):
        # libjpeg rounds the scaled size up, so ceil division is what the decoder will return.
        if -(-width // factor) >= target_w and -(-height // factor) >= target_h:
            best = factor
    return best


def as_rgb_uint8(image: np.ndarray, where: str = "", allow_mono: bool = False) -> np.ndarray:
    """Validate an image given to the core and return it as C-contiguous uint8.

    Accepts uint8 ``(H, W, 3)`` (and ``(H, W)`` when ``allow_mono``), or float in [0, 1] which is scaled
    and rounded; NaN, out-of-range floats, other dtypes and shapes raise :class:`ImageError`.
    """
    if not isinstance(image, np.ndarray):
        raise ImageError(f"{_prefix(where)}image must be a numpy array, got {type(image).__name__}")
    if image.ndim == 3 and image.shape[2] == 3:
        pass
    elif allow_mono and image.ndim == 2:
        pass
    else:
        expected = "(H, W, 3) or (H, W)" if allow_mono else "(H, W, 3)"
        raise ImageError(f"{_prefix(where)}image must have shape {expected}, got {image.shape}")
    if image.shape[0] == 0 or image.shape[1] == 0:
        raise ImageError(f"{_prefix(where)}zero-size image: shape {image.shape}")
    if np.issubdtype(image.dtype, np.floating):
        if np.isnan(image).any():
            raise ImageError(f"{_prefix(where)}float image contains NaN")
        lo, hi = float(image.min()), float(image.max())
        if lo < 0.0 or hi > 1.0:
            raise ImageError(f"{_prefix(where)}float image must lie in [0, 1], got range [{lo}, {hi}]")
        return np.ascontiguousarray(np.rint(image * 255.0).astype(np.uint8))
    if image.dtype != np.uint8:
        raise ImageError(f"{_prefix(where)}image must be uint8 or float in [0, 1], got dtype {image.dtype}")
    return np.ascontiguousarray(image)


def image_to_raw(image: np.ndarray, encoding: str = "rgb8", where: str = "") -> tuple[bytes, int]:
    """``(data, step)`` of a tightly packed raw buffer in ``encoding`` from an RGB (or mono) image.

    ``image`` is RGB ``(H, W, 3)``; for ``mono8`` a ``(H, W)`` array is taken as is and an RGB one is
    converted to luma.
    """
    channels = channels_of(encoding, where)
    image = as_rgb_uint8(image, where, allow_mono=True)
    if image.ndim == 2 and encoding != "mono8":
        image = cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)  # (H, W) -> (H, W, 3)
    if image.ndim == 2:
        out = image  # mono8 from a mono array: no conversion
    else:
        code = _FROM_RGB[encoding]
        out = image if code is None else cv2.cvtColor(image, code)
    return np.ascontiguousarray(out).tobytes(), image.shape[1] * channels


def image_to_compressed(image: np.ndarray, fmt: str = "jpeg", quality: int = 90, where: str = "") -> bytes:
    """JPEG/PNG bytes of an RGB image (``quality`` 1..100 for JPEG; ignored for PNG)."""
    kind = compressed_kind(fmt, where)
    if isinstance(quality, bool) or not isinstance(quality, int) or not 1 <= quality <= 100:
        raise ImageError(f"{_prefix(where)}quality must be an integer in [1, 100], got {quality!r}")
    image = as_rgb_uint8(image, where, allow_mono=True)
    bgr = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, quality] if kind == "jpeg" else [cv2.IMWRITE_PNG_COMPRESSION, 1]
    ok, encoded = cv2.imencode(COMPRESSED_FORMATS[kind], bgr, params)
    if not ok:
        raise ImageError(f"{_prefix(where)}cv2 could not encode a {image.shape} image as {kind}")
    return encoded.tobytes()


def resize(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize an RGB image to ``size = (W, H)`` with INTER_AREA (no-op when already that size)."""
    image = as_rgb_uint8(image)
    target = _check_target(size, "")
    assert target is not None
    return np.ascontiguousarray(_resize_any(image, target))
