"""Triangle meshes as binary PLY (vertex x y z float, face list uchar int), written and read exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from graspctl.errors import InputError
from graspctl.io.atomic import atomic_path


def write_mesh_ply(path: str | Path, vertices: np.ndarray, triangles: np.ndarray) -> None:
    header = (
        "ply\nformat binary_little_endian 1.0\n"
        f"element vertex {len(vertices)}\nproperty double x\nproperty double y\nproperty double z\n"
        f"element face {len(triangles)}\nproperty list uchar int vertex_indices\nend_header\n"
    )
    faces = np.empty(len(triangles), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    faces["n"] = 3
    faces["v"] = triangles
    with atomic_path(path) as tmp:
        tmp.write_bytes(header.encode() + np.asarray(vertices, "<f8").tobytes() + faces.tobytes())


def read_mesh_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (N, 3) and triangles (M, 3) of a PLY written by `write_mesh_ply` (or laid out like it)."""
    path = Path(path)
    try:
        content = path.read_bytes()
    except OSError as err:
        raise InputError(path, f"cannot read mesh ({err.strerror})") from None
    end = content.find(b"end_header\n")
    if not content.startswith(b"ply") or end < 0:
        raise InputError(path, "not a PLY mesh")
    header = content[:end].decode("ascii", "replace").split("\n")
    try:
        vertices_n = int(next(line.split()[2] for line in header if line.startswith("element vertex")))
        faces_n = int(next(line.split()[2] for line in header if line.startswith("element face")))
    except StopIteration:
        raise InputError(path, "PLY mesh without vertex or face element") from None
    if "format binary_little_endian 1.0" not in header or "property double x" not in header:
        raise InputError(path, "expected a binary little-endian PLY with double vertices")
    body = end + len(b"end_header\n")
    vertex_bytes = vertices_n * 24
    faces = np.frombuffer(
        content, dtype=[("n", "u1"), ("v", "<i4", (3,))], count=faces_n, offset=body + vertex_bytes
    )
    if np.any(faces["n"] != 3):
        raise InputError(path, "faces must be triangles")
    vertices = np.frombuffer(content, dtype="<f8", count=vertices_n * 3, offset=body).reshape(-1, 3)
    return vertices.copy(), faces["v"].astype(np.int32)


def read_mesh(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of any mesh file: graspctl's own PLY directly, other formats (OBJ, STL,
    other PLY layouts) through Open3D."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "mesh file not found")
    if path.suffix.lower() == ".ply":
        try:
            return read_mesh_ply(path)
        except InputError:
            pass
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)  # missing texture maps are fine
    mesh = o3d.io.read_triangle_mesh(Path(path))
    if len(mesh.triangles) == 0:
        raise InputError(path, "mesh has no triangles")
    return np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.triangles, dtype=np.int32)
