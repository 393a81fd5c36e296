"""Triangle meshes as plain arrays (primitives: box, cylinder, solids of revolution), with the few geometric
quantities that scene generation, visibility and grasp checks need."""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np


@dataclass(frozen=True)
class Mesh:
    """A closed triangle mesh: vertices (N, 3) float64 metres, triangles (M, 3) int32, outward winding."""

    vertices: np.ndarray
    triangles: np.ndarray

    @classmethod
    def from_open3d(cls, mesh: Any) -> Mesh:
        return cls(np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.triangles, dtype=np.int32))

    def to_open3d(self) -> Any:
        import open3d as o3d

        return o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(self.vertices), o3d.utility.Vector3iVector(self.triangles)
        )

    def transformed(self, transform: np.ndarray) -> Mesh:
        return Mesh(self.vertices @ transform[:3, :3].T + transform[:3, 3], self.triangles)

    @cached_property
    def _corners(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        v = self.vertices[self.triangles]
        return v[:, 0], v[:, 1], v[:, 2]

    @cached_property
    def triangle_normals(self) -> np.ndarray:
        a, b, c = self._corners
        n = np.cross(b - a, c - a)
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-18)

    @cached_property
    def triangle_areas(self) -> np.ndarray:
        a, b, c = self._corners
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)

    @cached_property
    def volume(self) -> float:
        a, b, c = self._corners
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)

    @cached_property
    def center_of_mass(self) -> np.ndarray:
        """Centroid of the enclosed solid (uniform density), from signed tetrahedra to the origin."""
        a, b, c = self._corners
        signed = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
        return ((a + b + c) / 4.0 * signed[:, None]).sum(axis=0) / signed.sum()

    def sample_surface(self, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Area-uniform surface points and their face normals."""
        faces = rng.choice(len(self.triangles), size=count, p=self.triangle_areas / self.triangle_areas.sum())
        r1, r2 = rng.random(count), rng.random(count)
        s = np.sqrt(r1)
        a, b, c = (corner[faces] for corner in self._corners)
        points = (1 - s)[:, None] * a + (s * (1 - r2))[:, None] * b + (s * r2)[:, None] * c
        return points, self.triangle_normals[faces]


def merged(meshes: list[Mesh]) -> Mesh:
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return Mesh(
        np.concatenate([m.vertices for m in meshes]),
        np.concatenate([m.triangles + o for m, o in zip(meshes, offsets, strict=True)]).astype(np.int32),
    )


def box(size: tuple[float, float, float], spacing: float = 0.01) -> Mesh:
    """A box centred on the origin, its faces subdivided so that vertices lie at most `spacing` apart."""
    half = np.asarray(size, dtype=float) / 2
    faces = []
    for axis in range(3):
        u, v = [a for a in range(3) if a != axis]
        nu, nv = (max(1, int(np.ceil(2 * half[a] / spacing))) for a in (u, v))
        gu, gv = np.meshgrid(np.linspace(-half[u], half[u], nu + 1), np.linspace(-half[v], half[v], nv + 1))
        for sign in (-1.0, 1.0):
            grid = np.zeros((gu.size, 3))
            grid[:, u], grid[:, v], grid[:, axis] = gu.ravel(), gv.ravel(), sign * half[axis]
            idx = np.arange(gu.size).reshape(gu.shape)
            quads = np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:], idx[1:, :-1]], axis=-1).reshape(-1, 4)
            tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
            # outward winding: (u x v) must point along sign * axis
            outward = np.cross(np.eye(3)[u], np.eye(3)[v])[axis] * sign
            faces.append(Mesh(grid, tris if outward > 0 else tris[:, ::-1]))
    return _welded(merged(faces))


def revolved(profile: np.ndarray, segments: int = 32) -> Mesh:
    """A closed solid of revolution about z from a (radius, z) profile running bottom to top.

    The first and last profile points must lie on the axis (radius 0) so the solid is closed.
    """
    angles = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    index: list[list[int]] = []
    vertices: list[list[float]] = []
    for radius, z in profile:
        if radius == 0:
            index.append([len(vertices)] * segments)
            vertices.append([0.0, 0.0, z])
        else:
            index.append(list(range(len(vertices), len(vertices) + segments)))
            vertices.extend(
                np.stack([radius * np.cos(angles), radius * np.sin(angles), np.full(segments, z)], 1)
            )
    triangles = []
    for lower, upper in itertools.pairwise(index):
        for k in range(segments):
            a, b = lower[k], lower[(k + 1) % segments]
            c, d = upper[(k + 1) % segments], upper[k]
            if a != b:
                triangles.append([a, b, c] if c != b else [a, b, d])
            if c != d:
                triangles.append([a, c, d])
    mesh = Mesh(np.asarray(vertices, dtype=float), np.asarray(triangles, dtype=np.int32))
    return mesh if mesh.volume > 0 else Mesh(mesh.vertices, mesh.triangles[:, ::-1])


def cylinder(radius: float, height: float, segments: int = 32, rings: int = 1) -> Mesh:
    """A cylinder centred on the origin with `rings` bands on its side (vertex spacing along z)."""
    zs = np.linspace(-height / 2, height / 2, rings + 1)
    caps = [(radius / 2, -height / 2), (radius / 2, height / 2)]
    profile = [(0.0, -height / 2), caps[0], *[(radius, z) for z in zs], caps[1], (0.0, height / 2)]
    return revolved(np.asarray(profile), segments)


def annulus(outer: float, inner: float, thickness: float, segments: int = 32) -> Mesh:
    """A flat washer: a closed ring centred on the origin, axis z."""
    angles = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    layers = [
        (outer, -thickness / 2),
        (outer, thickness / 2),
        (inner, thickness / 2),
        (inner, -thickness / 2),
    ]
    vertices = np.concatenate([np.column_stack([r * ring, np.full(segments, z)]) for r, z in layers])
    triangles = []
    for layer in range(4):
        lower, upper = layer * segments, ((layer + 1) % 4) * segments
        for k in range(segments):
            a, b = lower + k, lower + (k + 1) % segments
            c, d = upper + (k + 1) % segments, upper + k
            triangles += [[a, b, c], [a, c, d]]
    mesh = Mesh(vertices, np.asarray(triangles, dtype=np.int32))
    return mesh if mesh.volume > 0 else Mesh(mesh.vertices, mesh.triangles[:, ::-1])


def _welded(mesh: Mesh, tol: float = 1e-9) -> Mesh:
    """Merge coincident vertices so that the mesh is closed (shared edges share vertex indices)."""
    keys = np.round(mesh.vertices / tol).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    return Mesh(mesh.vertices[first], inverse.reshape(-1)[mesh.triangles].astype(np.int32))
