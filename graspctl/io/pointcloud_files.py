"""PCD (ascii, binary, binary_compressed) and PLY (ascii, binary) point-cloud files.

Fields map to `PointCloud` as PCL and Open3D name them: x y z -> points, rgb/rgba (packed 0x00RRGGBB)
or red green blue -> colours, normal_x.. or nx.. -> normals, anything else -> `fields`.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import numpy as np

from graspctl.core.pointcloud import PointCloud, pack_rgb, unpack_rgb
from graspctl.errors import InputError
from graspctl.io.atomic import atomic_path

_PCD_TYPES = {
    ("F", 4): "f4",
    ("F", 8): "f8",
    ("U", 1): "u1",
    ("U", 2): "u2",
    ("U", 4): "u4",
    ("I", 1): "i1",
    ("I", 2): "i2",
    ("I", 4): "i4",
    ("U", 8): "u8",
    ("I", 8): "i8",
}
_NORMAL_NAMES = (("normal_x", "normal_y", "normal_z"), ("nx", "ny", "nz"))


@dataclass(frozen=True)
class PcdHeader:
    version: str
    fields: tuple[str, ...]
    sizes: tuple[int, ...]
    types: tuple[str, ...]
    counts: tuple[int, ...]
    width: int
    height: int
    viewpoint: tuple[float, ...]
    points: int
    data: str
    data_offset: int

    def dtype(self) -> np.dtype:
        return np.dtype(
            [
                (n, "<" + _PCD_TYPES[(t, s)], (c,) if c > 1 else ())
                for n, s, t, c in zip(self.fields, self.sizes, self.types, self.counts, strict=True)
            ]
        )


def read_pcd_header(path: str | Path) -> PcdHeader:
    path = Path(path)
    with _open(path) as stream:
        head = stream.read(8192)
    return _parse_pcd_header(path, head)


def _parse_pcd_header(path: Path, head: bytes) -> PcdHeader:
    values: dict[str, list[str]] = {}
    offset = 0
    for raw_line in head.splitlines(keepends=True):
        offset += len(raw_line)
        line = raw_line.decode("ascii", "replace").strip()
        if not line or line.startswith("#"):
            continue
        key, *rest = line.split()
        values[key.upper()] = rest
        if key.upper() == "DATA":
            break
    else:
        raise InputError(path, "not a PCD file (no DATA line in the header)")
    try:
        fields = tuple(values["FIELDS"])
        n = len(fields)
        header = PcdHeader(
            version=values.get("VERSION", ["?"])[0],
            fields=fields,
            sizes=tuple(int(v) for v in values.get("SIZE", ["4"] * n)),
            types=tuple(v.upper() for v in values.get("TYPE", ["F"] * n)),
            counts=tuple(int(v) for v in values.get("COUNT", ["1"] * n)),
            width=int(values["WIDTH"][0]),
            height=int(values.get("HEIGHT", ["1"])[0]),
            viewpoint=tuple(float(v) for v in values.get("VIEWPOINT", ["0", "0", "0", "1", "0", "0", "0"])),
            points=int(values.get("POINTS", [0])[0])
            or int(values["WIDTH"][0]) * int(values.get("HEIGHT", ["1"])[0]),
            data=values["DATA"][0].lower(),
            data_offset=offset,
        )
        header.dtype()
    except (KeyError, IndexError, ValueError) as err:
        raise InputError(path, f"bad PCD header ({err})") from None
    if header.data not in ("ascii", "binary", "binary_compressed"):
        raise InputError(path, f"unknown PCD DATA kind {header.data!r}")
    return header


def read_pcd(path: str | Path) -> PointCloud:
    path = Path(path)
    with _open(path) as stream:
        content = stream.read()
    header = _parse_pcd_header(path, content[:8192])
    body = memoryview(content)[header.data_offset :]
    dtype = header.dtype()
    if header.data == "ascii":
        records = _parse_ascii(path, bytes(body), dtype, header.points)
    elif header.data == "binary":
        if len(body) < header.points * dtype.itemsize:
            raise InputError(
                path, f"truncated: {header.points} points need {header.points * dtype.itemsize} bytes"
            )
        records = np.frombuffer(body, dtype=dtype, count=header.points)
    else:
        records = _parse_compressed(path, body, dtype, header.points)
    cloud = _cloud_from_records(path, records)
    if header.height > 1 and header.width * header.height == header.points:
        cloud.grid = (header.width, header.height)
    return cloud


def _parse_ascii(path: Path, body: bytes, dtype: np.dtype, points: int) -> np.ndarray:
    columns = sum(int(np.prod(dtype[name].shape or (1,))) for name in _names(dtype))
    values = np.array(body.split(), dtype=np.float64)
    if values.size != points * columns:
        raise InputError(
            path, f"header says {points} points of {columns} values, file holds {values.size} values"
        )
    table = values.reshape(points, columns)
    records = np.empty(points, dtype=dtype)
    column = 0
    for name in _names(dtype):
        width = int(np.prod(dtype[name].shape or (1,)))
        block = table[:, column : column + width]
        if dtype[name].base.kind in "ui" and name in ("rgb", "rgba"):
            records[name] = block.reshape(records[name].shape).astype(np.uint32)
        elif dtype[name].base == np.float32 and name in ("rgb", "rgba"):
            records[name] = block.astype(np.float32).reshape(records[name].shape)
        else:
            records[name] = block.reshape(records[name].shape)
        column += width
    return records


def _parse_compressed(path: Path, body: memoryview, dtype: np.dtype, points: int) -> np.ndarray:
    """binary_compressed: two uint32 sizes, then LZF-compressed field-by-field (structure of arrays) data."""
    if len(body) < 8:
        raise InputError(path, "truncated binary_compressed PCD")
    compressed_size, raw_size = struct.unpack("<II", body[:8])
    try:
        raw = lzf_decompress(bytes(body[8 : 8 + compressed_size]), raw_size)
    except ValueError as err:
        raise InputError(path, f"corrupt binary_compressed data ({err})") from None
    records = np.empty(points, dtype=dtype)
    offset = 0
    for name in _names(dtype):
        field_bytes = points * dtype[name].itemsize
        records[name] = np.frombuffer(
            raw, dtype=dtype[name].base, count=points * max(1, int(np.prod(dtype[name].shape))), offset=offset
        ).reshape(records[name].shape)
        offset += field_bytes
    return records


def lzf_decompress(data: bytes, expected_size: int) -> bytes:
    """LibLZF decompression (the codec of PCL's binary_compressed)."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        ctrl = data[i]
        i += 1
        if ctrl < 32:
            length = ctrl + 1
            if i + length > n:
                raise ValueError("literal run past the end of the data")
            out += data[i : i + length]
            i += length
            continue
        length = ctrl >> 5
        if length == 7:
            length += data[i]
            i += 1
        back = ((ctrl & 31) << 8) + data[i] + 1
        i += 1
        length += 2
        start = len(out) - back
        if start < 0:
            raise ValueError("back reference before the start of the data")
        if back >= length:
            out += out[start : start + length]
        else:
            for k in range(length):
                out.append(out[start + k])
    if len(out) != expected_size:
        raise ValueError(f"decompressed {len(out)} bytes, header says {expected_size}")
    return bytes(out)


def lzf_literal_stream(data: bytes) -> bytes:
    """A valid LZF stream made of literal runs only: exact and simple, at 1/32 size overhead."""
    chunks = []
    for start in range(0, len(data), 32):
        chunk = data[start : start + 32]
        chunks.append(bytes([len(chunk) - 1]) + chunk)
    return b"".join(chunks)


def write_pcd(
    path: str | Path, cloud: PointCloud, data: str = "binary", grid: tuple[int, int] | None = None
) -> None:
    """Write x y z (+ rgb packed float, + normals, + extra fields), atomically. `grid` (width, height),
    or the cloud's own, writes an organised cloud, its points in row order (NaN for pixels without one)."""
    records = _records_from_cloud(cloud)
    width, height = grid or cloud.grid or (len(records), 1)
    if width * height != len(records):
        raise ValueError(f"a {width}x{height} grid needs {width * height} points, not {len(records)}")
    dtype = records.dtype
    fields, sizes, types, counts = [], [], [], []
    for name in _names(dtype):
        base = dtype[name].base
        fields.append(name)
        sizes.append(str(base.itemsize))
        types.append({"f": "F", "u": "U", "i": "I"}[base.kind])
        counts.append(str(int(np.prod(dtype[name].shape or (1,)))))
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
        f"FIELDS {' '.join(fields)}\nSIZE {' '.join(sizes)}\n"
        f"TYPE {' '.join(types)}\nCOUNT {' '.join(counts)}\n"
        f"WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {len(records)}\nDATA {data}\n"
    )
    if data == "ascii":
        columns = [records[n].reshape(len(records), -1) for n in _names(dtype)]
        formats = []
        for name, block in zip(_names(dtype), columns, strict=True):
            formats += ["%.9g" if dtype[name].base.kind == "f" else "%d"] * block.shape[1]
        table = np.hstack([c.astype(np.float64) for c in columns])
        lines = "\n".join(" ".join(f % v for f, v in zip(formats, row, strict=True)) for row in table)
        payload = (lines + "\n").encode()
    elif data == "binary":
        payload = records.tobytes()
    elif data == "binary_compressed":
        raw = b"".join(np.ascontiguousarray(records[n]).tobytes() for n in _names(dtype))
        packed = lzf_literal_stream(raw)
        payload = struct.pack("<II", len(packed), len(raw)) + packed
    else:
        raise ValueError(f"unknown PCD data kind {data!r}")
    with atomic_path(path) as tmp:
        tmp.write_bytes(header.encode() + payload)


# --- PLY ---------------------------------------------------------------------------------------------

_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


def read_ply(path: str | Path) -> PointCloud:
    """The vertex element of a PLY file (it must be the first element; faces after it are ignored)."""
    path = Path(path)
    with _open(path) as stream:
        content = stream.read()
    end = content.find(b"end_header")
    if not content.startswith(b"ply") or end < 0:
        raise InputError(path, "not a PLY file")
    body_start = content.index(b"\n", end) + 1
    lines = content[:end].decode("ascii", "replace").splitlines()
    fmt, vertex_count, element = None, 0, None
    properties: list[tuple[str, str]] = []
    for line in lines:
        words = line.split()
        if not words:
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            element = words[1]
            if element == "vertex":
                vertex_count = int(words[2])
            elif not properties:
                raise InputError(path, f"element {element!r} comes before the vertices")
        elif words[0] == "property" and element == "vertex":
            if words[1] == "list" or words[1] not in _PLY_TYPES:
                raise InputError(path, f"unsupported vertex property {' '.join(words[1:])!r}")
            properties.append((words[2], _PLY_TYPES[words[1]]))
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian") or not properties:
        raise InputError(path, f"unsupported PLY format {fmt!r}")
    if fmt == "ascii":
        dtype = np.dtype([(n, "<" + t) for n, t in properties])
        rows = content[body_start:].split(b"\n")[:vertex_count]
        table = np.array(b" ".join(rows).split(), dtype=np.float64)
        if table.size != vertex_count * len(properties):
            raise InputError(path, f"expected {vertex_count} vertices of {len(properties)} values")
        table = table.reshape(vertex_count, len(properties))
        records = np.empty(vertex_count, dtype=dtype)
        for i, (name, _) in enumerate(properties):
            records[name] = table[:, i]
    else:
        endian = "<" if fmt == "binary_little_endian" else ">"
        dtype = np.dtype([(n, endian + t) for n, t in properties])
        if len(content) - body_start < vertex_count * dtype.itemsize:
            raise InputError(
                path, f"truncated: {vertex_count} vertices need {vertex_count * dtype.itemsize} bytes"
            )
        records = np.frombuffer(content, dtype=dtype, count=vertex_count, offset=body_start)
    return _cloud_from_records(path, records)


def write_ply(path: str | Path, cloud: PointCloud, binary: bool = True) -> None:
    names = ["x", "y", "z"]
    columns = [cloud.points[:, i].astype("<f4") for i in range(3)]
    types = ["float"] * 3
    if cloud.normals is not None:
        names += ["nx", "ny", "nz"]
        columns += [cloud.normals[:, i].astype("<f4") for i in range(3)]
        types += ["float"] * 3
    if cloud.colors is not None:
        names += ["red", "green", "blue"]
        columns += [cloud.colors[:, i].astype("u1") for i in range(3)]
        types += ["uchar"] * 3
    header = "ply\nformat {} 1.0\nelement vertex {}\n{}end_header\n".format(
        "binary_little_endian" if binary else "ascii",
        len(cloud),
        "".join(f"property {t} {n}\n" for t, n in zip(types, names, strict=True)),
    )
    records = np.empty(len(cloud), dtype=[(n, c.dtype) for n, c in zip(names, columns, strict=True)])
    for name, column in zip(names, columns, strict=True):
        records[name] = column
    if binary:
        payload = records.tobytes()
    else:
        formats = ["%.9g" if c.dtype.kind == "f" else "%d" for c in columns]
        payload = "".join(
            " ".join(f % v for f, v in zip(formats, row, strict=True)) + "\n" for row in records.tolist()
        ).encode()
    with atomic_path(path) as tmp:
        tmp.write_bytes(header.encode() + payload)


# --- shared ------------------------------------------------------------------------------------------


def _names(dtype: np.dtype) -> tuple[str, ...]:
    """A structured dtype's field names (none for a plain one)."""
    return dtype.names or ()


def _cloud_from_records(path: Path, records: np.ndarray) -> PointCloud:
    names = _names(records.dtype)
    if not {"x", "y", "z"} <= set(names):
        raise InputError(path, f"no x, y, z fields (fields: {' '.join(names)})")
    points = np.stack([records[c].astype(np.float32) for c in "xyz"], axis=1)
    used = {"x", "y", "z"}
    colors = None
    for packed in ("rgb", "rgba"):
        if packed in names:
            colors = unpack_rgb(records[packed])
            used.add(packed)
    if colors is None and {"red", "green", "blue"} <= set(names):
        colors = np.stack([records[c] for c in ("red", "green", "blue")], axis=1).astype(np.uint8)
        used |= {"red", "green", "blue"}
    normals = None
    for triple in _NORMAL_NAMES:
        if set(triple) <= set(names):
            normals = np.stack([records[c].astype(np.float32) for c in triple], axis=1)
            used |= set(triple)
    extra = {n: np.ascontiguousarray(records[n]) for n in names if n not in used}
    return PointCloud(points, colors=colors, normals=normals, fields=extra)


def _records_from_cloud(cloud: PointCloud) -> np.ndarray:
    layout: list[tuple] = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if cloud.colors is not None:
        layout.append(("rgb", "<f4"))
    if cloud.normals is not None:
        layout += [("normal_x", "<f4"), ("normal_y", "<f4"), ("normal_z", "<f4")]
    layout += [
        (name, values.dtype.newbyteorder("<"), values.shape[1:]) for name, values in cloud.fields.items()
    ]
    records = np.empty(len(cloud), dtype=layout)
    for i, c in enumerate("xyz"):
        records[c] = cloud.points[:, i]
    if cloud.colors is not None:
        records["rgb"] = pack_rgb(cloud.colors)
    if cloud.normals is not None:
        for i, c in enumerate(("normal_x", "normal_y", "normal_z")):
            records[c] = cloud.normals[:, i]
    for name, values in cloud.fields.items():
        records[name] = values
    return records


def _open(path: Path) -> BinaryIO:
    try:
        return path.open("rb")
    except FileNotFoundError:
        raise InputError(path, "no such file") from None
    except OSError as err:
        raise InputError(path, f"cannot open ({err.strerror})") from None
