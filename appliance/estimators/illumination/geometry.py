"""Scene geometry: meshes (trimesh), ray casting (Embree through embreex when it is installed,
else trimesh's own triangle intersector), pixel rays with lens distortion, sky visibility C_j
by cosine-weighted hemisphere sampling and sun visibility S_j by shadow rays."""

from __future__ import annotations

import cv2
import numpy as np
import trimesh

from appliance.errors import ConfigError
from appliance.estimators.illumination.scene import Camera, Scene

RAY_OFFSET_M = 1e-3  # shadow/sky rays start this far off the surface, against self-hits


def ray_engine_name(mesh: trimesh.Trimesh) -> str:
    return "embree" if "pyembree" in type(mesh.ray).__module__ else "trimesh"


class SceneGeometry:
    """All surfaces of a scene in one mesh; ``face_surface[f]`` is the surface index of face f."""

    def __init__(self, scene: Scene, meshes: list[trimesh.Trimesh] | None = None, *,
                 engine: str = "auto") -> None:
        """``engine``: auto (Embree when embreex is installed) or trimesh (its own intersector)."""
        if meshes is None:
            meshes = [load_mesh(scene, index) for index in range(len(scene.surfaces))]
        owners = [np.full(len(mesh.faces), index) for index, mesh in enumerate(meshes)]
        self.scene = scene
        self.mesh = trimesh.util.concatenate(meshes)
        self.face_surface = np.concatenate(owners)
        self.face_normals = np.asarray(self.mesh.face_normals)
        self.diffuse = np.array([s.diffuse for s in scene.surfaces])
        if engine == "trimesh":
            self.mesh.ray = trimesh.ray.ray_triangle.RayMeshIntersector(self.mesh)
        self.engine = ray_engine_name(self.mesh)

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                           np.ndarray, np.ndarray]:
        """First hits: (points (n,3), normals facing the ray (n,3), surface index or -1, hit mask)."""
        n = len(origins)
        points = np.full((n, 3), np.nan)
        normals = np.zeros((n, 3))
        surface = np.full(n, -1)
        if n == 0:
            return points, normals, surface, np.zeros(0, bool)
        locations, rays, tris = self.mesh.ray.intersects_location(origins, directions,
                                                                  multiple_hits=False)
        hit = np.zeros(n, bool)
        if len(rays):
            points[rays] = locations
            face_normal = self.face_normals[tris]
            towards = np.where(np.einsum("ij,ij->i", face_normal, directions[rays]) > 0, -1.0, 1.0)
            normals[rays] = face_normal * towards[:, None]
            surface[rays] = self.face_surface[tris]
            hit[rays] = True
        return points, normals, surface, hit

    def blocked(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """Whether each ray hits anything."""
        if len(origins) == 0:
            return np.zeros(0, bool)
        return np.asarray(self.mesh.ray.intersects_any(origins, directions), bool)

    def sun_visible(self, points: np.ndarray, normals: np.ndarray, sun: np.ndarray) -> np.ndarray:
        """S_j: True where the point faces the sun and no surface lies between (shadow rays)."""
        facing = normals @ sun > 0.0
        visible = np.zeros(len(points), bool)
        if sun[2] <= 0.0 or not facing.any():
            return visible
        idx = np.flatnonzero(facing)
        origins = points[idx] + normals[idx] * RAY_OFFSET_M
        visible[idx] = ~self.blocked(origins, np.broadcast_to(sun, origins.shape).copy())
        return visible

    def sky_visibility(self, points: np.ndarray, normals: np.ndarray, rays: int = 256,
                       seed: int = 0, rotate: bool = True) -> np.ndarray:
        """C_j: cosine-weighted fraction of the sky hemisphere seen from each point (1 = open sky
        above a horizontal surface). ``rotate`` spins the ray set randomly per point."""
        directions = hemisphere_rays(normals, rays, seed, rotate)  # (n, rays, 3)
        origins = np.repeat(points + normals * RAY_OFFSET_M, rays, axis=0)
        flat = directions.reshape(-1, 3)
        escapes = ~self.blocked(origins, flat) & (flat[:, 2] > 0.0)  # below the horizon is ground
        return escapes.reshape(len(points), rays).mean(axis=1)


def load_mesh(scene: Scene, index: int) -> trimesh.Trimesh:
    """Load surface ``index``'s mesh (PLY, OBJ, glTF); errors name the key."""
    surface = scene.surfaces[index]
    try:
        loaded = trimesh.load(surface.mesh, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds
        raise ConfigError(f"surfaces[{index}].mesh: cannot load {surface.mesh}: {exc}",
                          str(scene.path)) from exc
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise ConfigError(f"surfaces[{index}].mesh: {surface.mesh} has no triangles", str(scene.path))
    return loaded


def cosine_directions(rays: int, seed: int = 0) -> np.ndarray:
    """A stratified cosine-weighted set of local directions (z = normal), shape (rays, 3)."""
    rng = np.random.default_rng(seed)
    golden = (np.sqrt(5.0) - 1.0) / 2.0
    u1 = (np.arange(rays) + rng.uniform(0, 1)) / rays
    u2 = (np.arange(rays) * golden + rng.uniform(0, 1)) % 1.0
    r, phi = np.sqrt(u1), 2 * np.pi * u2
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(0.0, 1 - u1))], axis=-1)


def tangent_frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents perpendicular to each normal."""
    helper = np.where(np.abs(normals[:, 2:3]) < 0.9, [[0.0, 0.0, 1.0]], [[1.0, 0.0, 0.0]])
    t1 = np.cross(normals, helper)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    return t1, np.cross(normals, t1)


def hemisphere_rays(normals: np.ndarray, rays: int, seed: int = 0, rotate: bool = True) -> np.ndarray:
    """Cosine-weighted directions around each normal, shape (n, rays, 3)."""
    local = cosine_directions(rays, seed)
    t1, t2 = tangent_frames(normals)
    if rotate:
        angle = np.random.default_rng(seed + 1).uniform(0, 2 * np.pi, len(normals))
        c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
        t1, t2 = c * t1 + s * t2, -s * t1 + c * t2
    return (local[None, :, 0:1] * t1[:, None] + local[None, :, 1:2] * t2[:, None]
            + local[None, :, 2:3] * normals[:, None])


def pixel_rays(camera: Camera, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Scene-frame (origins, unit directions) of pixel centres (n, 2) in the distorted image."""
    pts = np.asarray(pixels, np.float64).reshape(-1, 1, 2)
    normalised = cv2.undistortPoints(pts, camera.matrix, camera.distortion).reshape(-1, 2)
    rays = np.column_stack([normalised, np.ones(len(normalised))])
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    directions = rays @ camera.camera_to_scene[:3, :3].T
    return np.broadcast_to(camera.centre, directions.shape).copy(), directions


def project(camera: Camera, points: np.ndarray) -> np.ndarray:
    """Pixel coordinates (n, 2) of scene points, with distortion."""
    pose = np.linalg.inv(camera.camera_to_scene)
    rvec, _ = cv2.Rodrigues(pose[:3, :3])
    pixels, _ = cv2.projectPoints(np.asarray(points, np.float64).reshape(-1, 1, 3), rvec, pose[:3, 3],
                                  camera.matrix, camera.distortion)
    return pixels.reshape(-1, 2)
