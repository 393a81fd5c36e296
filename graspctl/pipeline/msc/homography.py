"""The surface viewpoint of the multi-cup paper, eqs. (1)-(6): a virtual camera c2 a distance `d_off`
above a planar surface, looking straight at it, and the homography G that maps pixels of the real camera
c1 onto pixels of c2 for points of that plane.

Frames here are all expressed in the capture's camera frame (the paper's world frame w is arbitrary: it
cancels in eq. 1). A surface frame has columns [x_s, y_s, z_s] with z_s the gripper's approach, into the
surface. The text's d_off = [0, 0, 1] belongs to a surface frame whose z is the outward normal, with a
camera that must then look back along -z; writing z along the approach and the offset as -d_off along
it gives the same camera with an identity rotation block, as eq. (2) has it.

Eq. (4) as printed subtracts t nᵀ/(o·n); for the plane nᵀX = nᵀo in c1 and X2 = R X1 + t the
plane-induced homography is R + t nᵀ/(nᵀo), which is what is used (the unit tests check that the
surface centre and corners land where they must)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

D_OFF_M = 1.0  # the paper's offset of the virtual camera from the surface


@dataclass(frozen=True)
class SurfaceView:
    """A planar surface seen from its own virtual camera.

    `rotation` is the surface frame (columns x_s, y_s, z_s = approach) and `centre` the surface centre,
    both in the capture's camera frame; `K` the real camera's intrinsics."""

    rotation: np.ndarray
    centre: np.ndarray
    K: np.ndarray
    d_off: float = D_OFF_M

    @property
    def approach(self) -> np.ndarray:
        return self.rotation[:, 2]

    def camera_pose(self) -> np.ndarray:
        """Eq. (2): the pose of c2 in c1 (4x4)."""
        pose = np.eye(4)
        pose[:3, :3] = self.rotation
        pose[:3, 3] = self.centre - self.d_off * self.approach
        return pose

    def c2_from_c1(self) -> np.ndarray:
        """Eq. (1): the rigid transform taking c1 coordinates to c2 coordinates (4x4)."""
        pose = self.camera_pose()
        inverse = np.eye(4)
        inverse[:3, :3] = pose[:3, :3].T
        inverse[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
        return inverse

    def euclidean_homography(self) -> np.ndarray:
        """Eq. (4): c2_H_c1 for points of the surface plane (normalised image coordinates)."""
        transform = self.c2_from_c1()
        rotation, translation = transform[:3, :3], transform[:3, 3]
        normal = self.approach
        return rotation + np.outer(translation, normal) / float(normal @ self.centre)

    def pixel_homography(self, scale: float = 1.0) -> np.ndarray:
        """Eq. (3): G = K* H K*^-1, mapping c1 pixels to c2 pixels at `scale` (eq. 5)."""
        scaled = scaled_intrinsics(self.K, scale)
        return scaled @ self.euclidean_homography() @ np.linalg.inv(scaled)

    def surface_pixels(self, offsets_m: np.ndarray, scale: float = 1.0) -> np.ndarray:
        """Points of the surface at in-plane offsets (N, 2) along x_s, y_s to c2 pixel coordinates: the
        virtual camera looks straight at the plane, so this is a scaling about the principal point."""
        scaled = scaled_intrinsics(self.K, scale)
        offsets_m = np.asarray(offsets_m, dtype=float).reshape(-1, 2)
        return np.column_stack(
            [
                scaled[0, 0] * offsets_m[:, 0] / self.d_off + scaled[0, 2],
                scaled[1, 1] * offsets_m[:, 1] / self.d_off + scaled[1, 2],
            ]
        )

    def surface_offsets(self, pixels: np.ndarray, scale: float = 1.0) -> np.ndarray:
        """Inverse of `surface_pixels`: c2 pixels (N, 2) to in-plane offsets in metres."""
        scaled = scaled_intrinsics(self.K, scale)
        pixels = np.asarray(pixels, dtype=float).reshape(-1, 2)
        return np.column_stack(
            [
                (pixels[:, 0] - scaled[0, 2]) * self.d_off / scaled[0, 0],
                (pixels[:, 1] - scaled[1, 2]) * self.d_off / scaled[1, 1],
            ]
        )

    def point(self, offsets_m: np.ndarray) -> np.ndarray:
        """In-plane offsets (N, 2) to camera-frame points (N, 3) on the surface."""
        offsets_m = np.asarray(offsets_m, dtype=float).reshape(-1, 2)
        return self.centre + offsets_m @ self.rotation[:, :2].T


def scaled_intrinsics(K: np.ndarray, scale: float) -> np.ndarray:
    """Eq. (5): the intrinsic matrix of a feature map `scale` times the image's size."""
    scaled = np.array(K, dtype=float, copy=True)
    scaled[:2, :] *= scale
    scaled[2] = [0.0, 0.0, 1.0]
    return scaled


def feature_scale(image_shape: tuple[int, ...], feature_shape: tuple[int, ...]) -> float:
    """Eq. (6): the smaller of the height and width ratios between a feature map and the image."""
    return min(feature_shape[1] / image_shape[1], feature_shape[0] / image_shape[0])


def apply_homography(matrix: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Pixels (..., 2) through a 3x3 homography."""
    pixels = np.asarray(pixels, dtype=float)
    flat = pixels.reshape(-1, 2)
    mapped = np.column_stack([flat, np.ones(len(flat))]) @ np.asarray(matrix, dtype=float).T
    return (mapped[:, :2] / mapped[:, 2:3]).reshape(pixels.shape)
