"""Image encodings of ROS and of capture folders, to and from the model's RGB uint8 and depth float metres.

Depth conventions (REP 118): 16UC1 and mono16 hold millimetres with 0 = no reading; 32FC1 holds metres
with 0, NaN or inf = no reading. Every decoder returns depth as float32 metres with NaN where invalid.
"""

from __future__ import annotations

import struct
from pathlib import Path

import cv2
import numpy as np

from graspctl.errors import InputError
from graspctl.io.limits import over_limit

COLOR_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8")
DEPTH_ENCODINGS = ("16UC1", "mono16", "32FC1")
_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1, "16UC1": 1, "mono16": 1, "32FC1": 1}
_DTYPES = {"16UC1": np.uint16, "mono16": np.uint16, "32FC1": np.float32}
MM_PER_M = 1000.0


class CodecError(ValueError):
    """An image that cannot be decoded; the caller adds the file name."""


def decode_raw(
    encoding: str, height: int, width: int, step: int, data: np.ndarray, bigendian: bool = False
) -> np.ndarray:
    """A `sensor_msgs/Image` payload as an (H, W) or (H, W, C) array of its native type."""
    if encoding not in _CHANNELS:
        raise CodecError(f"unsupported image encoding {encoding!r}")
    channels = _CHANNELS[encoding]
    dtype = np.dtype(_DTYPES.get(encoding, np.uint8)).newbyteorder(">" if bigendian else "<")
    row_bytes = width * channels * dtype.itemsize
    buffer = np.frombuffer(data, dtype=np.uint8)
    if step < row_bytes or buffer.size < step * height:
        raise CodecError(
            f"image data holds {buffer.size} bytes, {encoding} {width}x{height} needs {step * height}"
        )
    rows = buffer[: step * height].reshape(height, step)[:, :row_bytes]
    image = np.ascontiguousarray(rows).view(dtype).reshape(height, width, channels)
    if dtype.byteorder == ">":
        image = image.astype(dtype.newbyteorder("="))
    return image[:, :, 0] if channels == 1 else image


def to_rgb(image: np.ndarray, encoding: str) -> np.ndarray:
    """Decoded colour image to HxWx3 uint8 RGB."""
    if encoding == "rgb8":
        return image
    if encoding == "bgr8":
        return np.ascontiguousarray(image[:, :, ::-1])
    if encoding == "rgba8":
        return np.ascontiguousarray(image[:, :, :3])
    if encoding == "bgra8":
        return np.ascontiguousarray(image[:, :, 2::-1])
    if encoding == "mono8":
        return np.repeat(image[:, :, None], 3, axis=2)
    raise CodecError(f"encoding {encoding!r} is not a colour encoding")


def to_depth_metres(image: np.ndarray, metres_per_unit: float) -> np.ndarray:
    """Integer or float depth to float32 metres, with zero and non-finite readings as NaN."""
    depth = image.astype(np.float32) * np.float32(metres_per_unit)
    depth[~(depth > 0) | ~np.isfinite(depth)] = np.nan
    return depth


def depth_from_encoding(image: np.ndarray, encoding: str) -> np.ndarray:
    if encoding in ("16UC1", "mono16"):
        return to_depth_metres(image, 1.0 / MM_PER_M)
    if encoding == "32FC1":
        return to_depth_metres(image, 1.0)
    raise CodecError(f"encoding {encoding!r} is not a depth encoding")


def depth_to_millimetres(depth: np.ndarray) -> np.ndarray:
    """Float metres (NaN invalid) to uint16 millimetres (0 invalid), rounding to the nearest millimetre."""
    return depth_to_units(depth, 1.0 / MM_PER_M)


def depth_to_units(depth: np.ndarray, metres_per_unit: float) -> np.ndarray:
    units = np.rint(np.nan_to_num(depth, nan=0.0) / metres_per_unit)
    if units.max(initial=0) > np.iinfo(np.uint16).max:
        raise CodecError(
            f"depth {np.nanmax(depth):.3f} m does not fit 16 bits at {metres_per_unit} m per unit"
        )
    return units.astype(np.uint16)


def depth_to_float(depth: np.ndarray) -> np.ndarray:
    """Float metres for 32FC1: invalid pixels become 0, as ROS drivers write them."""
    return np.nan_to_num(depth, nan=0.0).astype(np.float32)


# --- compressed images (sensor_msgs/CompressedImage) -------------------------------------------------

_COMPRESSED_DEPTH_HEADER = struct.Struct("<iff")  # compression format, depthQuantA, depthQuantB
# compressed_depth_image_transport defaults: quantisation 100 gives A = 100 * 101, depth_max 10 m.
_DEPTH_QUANT_A = 100.0 * 101.0
_DEPTH_MAX_M = 10.0


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def incomplete_reason(data: bytes) -> str | None:
    """Why a PNG or JPEG file's bytes cannot be a whole image, or None when they can (or are another
    format). Checked before decoding: libjpeg decodes a cut-off JPEG to a grey lower half with only a
    warning, and both decoders print to stderr."""
    if data.startswith(_PNG_SIGNATURE):
        offset = len(_PNG_SIGNATURE)
        while offset + 8 <= len(data):
            (length,) = struct.unpack(">I", data[offset : offset + 4])
            kind = data[offset + 4 : offset + 8]
            offset += 12 + length
            if offset > len(data):
                return f"truncated PNG: its {kind.decode('latin-1')!r} chunk runs past the end of the file"
            if kind == b"IEND":
                return None
        return "truncated PNG: no IEND chunk"
    if data.startswith(b"\xff\xd8"):
        return (
            None if data.rstrip(b"\x00").endswith(b"\xff\xd9") else "truncated JPEG: no end-of-image marker"
        )
    return None


def declared_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) that a PNG's IHDR or a JPEG's frame header declares, before any decoding (None
    for other formats or a header that cannot be found)."""
    if data.startswith(_PNG_SIGNATURE) and data[12:16] == b"IHDR" and len(data) >= 24:
        return struct.unpack(">II", data[16:24])
    if data.startswith(b"\xff\xd8"):
        offset = 2
        while offset + 9 <= len(data) and data[offset] == 0xFF:
            marker = data[offset + 1]
            (length,) = struct.unpack(">H", data[offset + 2 : offset + 4])
            if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):  # a start-of-frame
                height, width = struct.unpack(">HH", data[offset + 5 : offset + 9])
                return width, height
            offset += 2 + length
    return None


def _too_large(data: bytes) -> str | None:
    size = declared_size(data)
    if size is None:
        return None
    reason = over_limit(*size)
    return None if reason is None else f"its header says it {reason}"


def read_image(path: Path, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """A PNG or JPEG file as OpenCV decodes it (BGR for colour), refused when it is missing, cut off or
    does not decode. Raises `CodecError`; the caller adds what the image was for."""
    try:
        data = Path(path).read_bytes()
    except OSError as err:
        raise CodecError(f"cannot be read ({err.strerror or err})") from None
    if not data:
        raise CodecError("is empty")
    if (reason := incomplete_reason(data) or _too_large(data)) is not None:
        raise CodecError(reason)
    image = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if image is None:
        raise CodecError("does not decode as an image")
    return image


def load_image(path: Path, flags: int = cv2.IMREAD_UNCHANGED, what: str = "image") -> np.ndarray:
    """`read_image` for a reader: a file that is missing, cut off or does not decode is an `InputError`
    naming it and what it was for."""
    try:
        return read_image(path, flags)
    except CodecError as err:
        raise InputError(path, f"{what}: {err}") from None


def decode_compressed(fmt: str, data: np.ndarray) -> tuple[np.ndarray, str]:
    """Decode a CompressedImage; returns (image, encoding) where encoding tells colour from depth.

    Accepts the image_transport formats: plain "jpeg"/"png", "<enc>; jpeg compressed <enc>", and the
    compressed_depth_image_transport form "<16UC1|32FC1>; compressedDepth [png]" with its 12-byte header.
    """
    buffer = np.frombuffer(data, dtype=np.uint8)
    if (reason := incomplete_reason(buffer.tobytes()) or _too_large(buffer.tobytes())) is not None:
        raise CodecError(f"compressed image ({fmt!r}): {reason}")
    parts = [p.strip() for p in fmt.split(";")]
    if len(parts) > 1 and parts[1].startswith("compressedDepth"):
        return _decode_compressed_depth(parts[0], buffer), "32FC1"
    image = cv2.imdecode(buffer, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise CodecError(f"compressed image ({fmt!r}) does not decode")
    if image.dtype == np.uint16 and image.ndim == 2:
        return image, "16UC1"
    if image.ndim == 2:
        return image, "mono8"
    if image.shape[2] == 4:
        return np.ascontiguousarray(image[:, :, 2::-1]), "rgb8"
    return np.ascontiguousarray(image[:, :, ::-1]), "rgb8"


def _decode_compressed_depth(encoding: str, buffer: np.ndarray) -> np.ndarray:
    if buffer.size <= _COMPRESSED_DEPTH_HEADER.size:
        raise CodecError("compressedDepth message is shorter than its header")
    _, quant_a, quant_b = _COMPRESSED_DEPTH_HEADER.unpack(buffer[: _COMPRESSED_DEPTH_HEADER.size].tobytes())
    image = cv2.imdecode(buffer[_COMPRESSED_DEPTH_HEADER.size :], cv2.IMREAD_UNCHANGED)
    if image is None or image.dtype != np.uint16:
        raise CodecError("compressedDepth payload is not a 16-bit PNG")
    if encoding == "16UC1":
        return to_depth_metres(image, 1.0 / MM_PER_M)
    if encoding == "32FC1":
        inverse = image.astype(np.float32)
        with np.errstate(divide="ignore"):
            depth = np.float32(quant_a) / (inverse - np.float32(quant_b))
        depth[image == 0] = np.nan
        return to_depth_metres(depth, 1.0)
    raise CodecError(f"compressedDepth of encoding {encoding!r} is not supported")


def encode_compressed_color(rgb: np.ndarray, fmt: str, jpeg_quality: int = 95) -> tuple[str, bytes]:
    """RGB to a CompressedImage payload in image_transport's format naming."""
    bgr = rgb[:, :, ::-1]
    if fmt == "jpeg":
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
    elif fmt == "png":
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    else:
        raise CodecError(f"unknown colour compression {fmt!r}")
    if not ok:
        raise CodecError(f"{fmt} encoding failed")
    return f"rgb8; {fmt} compressed bgr8", buf.tobytes()


def encode_compressed_depth(depth: np.ndarray, encoding: str = "16UC1") -> tuple[str, bytes]:
    """Depth in metres to a compressedDepth payload (16UC1 millimetres or 32FC1 inverse-depth quantised)."""
    if encoding == "16UC1":
        image = depth_to_millimetres(depth)
        header = _COMPRESSED_DEPTH_HEADER.pack(0, 0.0, 0.0)
    elif encoding == "32FC1":
        quant_b = 1.0 - _DEPTH_QUANT_A / _DEPTH_MAX_M
        with np.errstate(divide="ignore", invalid="ignore"):
            usable = np.isfinite(depth) & (depth > 0) & (depth < _DEPTH_MAX_M)
            inverse = np.where(usable, _DEPTH_QUANT_A / depth + quant_b, 0.0)
        image = np.clip(np.rint(inverse), 0, 65535).astype(np.uint16)
        header = _COMPRESSED_DEPTH_HEADER.pack(0, _DEPTH_QUANT_A, quant_b)
    else:
        raise CodecError(f"compressedDepth of encoding {encoding!r} is not supported")
    ok, buf = cv2.imencode(".png", image, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise CodecError("png encoding failed")
    return f"{encoding}; compressedDepth png", header + buf.tobytes()
