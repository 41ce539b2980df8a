"""Painter's-algorithm rendering of faces through a camera calibration, to JPEG.

Ground layers are drawn first in layer order (they are coplanar, so depth would not order them);
object parts follow, far objects first, each object's parts in their own order. Polygons that
cross the near plane are clipped against it before projection, so nothing behind the camera
folds into the image.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image, ImageDraw

from silog.synth.cameras import Camera
from silog.synth.meshes import UPRIGHT, Faces
from silog.synth.world import Palette, blend

NEAR_M = 0.3
JPEG_QUALITY = 87
SKY_BAND_PX = 8  # gradient step; invisible at any size


def to_vehicle(points: np.ndarray, ego_x: float, ego_y: float, ego_heading: float) -> np.ndarray:
    """World (N, 3) -> the ego's vehicle frame at this instant (z is shared)."""
    c, s = np.cos(ego_heading), np.sin(ego_heading)
    dx, dy = points[:, 0] - ego_x, points[:, 1] - ego_y
    return np.stack([dx * c + dy * s, -dx * s + dy * c, points[:, 2]], axis=1)


class FrameView:
    """The faces of one frame in the ego's vehicle frame, shared by the eight cameras."""

    def __init__(self, faces: Faces, ego_x: float, ego_y: float, ego_heading: float) -> None:
        self.faces = faces
        self.vertices = to_vehicle(faces.vertices, ego_x, ego_y, ego_heading)
        c, s = np.cos(ego_heading), np.sin(ego_heading)
        n = faces.normals
        self.normals = np.stack(
            [n[:, 0] * c + n[:, 1] * s, -n[:, 0] * s + n[:, 1] * c, n[:, 2]], axis=1
        )
        self.anchors = to_vehicle(faces.anchors, ego_x, ego_y, ego_heading)
        self.starts = faces.starts
        self.colors = [tuple(c) for c in faces.colors.tolist()]
        self.upright = faces.layer == UPRIGHT


def sky_background(camera: Camera, palette: Palette) -> Image.Image:
    """The camera's empty image: a gradient from the zenith colour down to the horizon.

    It depends only on the calibration and the palette, so a sequence renders it once.
    """
    width, height = camera.size
    image = Image.new("RGB", (width, height), palette.sky_horizon)
    draw = ImageDraw.Draw(image)
    forward = camera.rotation[:, 0].copy()
    forward[2] = 0.0
    forward /= max(float(np.linalg.norm(forward)), 1e-9)
    far = camera.to_camera(camera.position + 1000.0 * forward)[None, :]
    horizon = float(camera.project(far)[0, 1]) if far[0, 0] > 0 else height / 2
    bottom = int(min(max(horizon + 0.02 * height, 0), height))
    bands = max(bottom // SKY_BAND_PX, 1)
    edges = np.linspace(0, bottom, bands + 1).astype(int)
    for band in range(bands):
        mix = (band + 0.5) / bands
        color = blend(palette.sky_top, palette.sky_horizon, mix)
        draw.rectangle([0, int(edges[band]), width, int(edges[band + 1])], fill=color)
    return image


def render(view: FrameView, camera: Camera, background: Image.Image) -> Image.Image:
    width, height = camera.size
    image = background.copy()
    faces = view.faces
    if not len(faces.counts):
        return image
    draw = ImageDraw.Draw(image)
    cam = camera.to_camera(view.vertices)
    first = view.starts[:-1]
    front = cam[:, 0] > NEAR_M
    all_front = np.logical_and.reduceat(front, first)
    any_front = np.logical_or.reduceat(front, first)
    facing = np.einsum("ij,ij->i", view.normals, view.vertices[first] - camera.position) < 0
    visible = any_front & (~view.upright | facing)
    safe_x = np.where(front, cam[:, 0], 1.0)
    f_u, f_v, c_u, c_v = (float(v) for v in camera.calibration.intrinsic[:4])
    u = f_u * (-cam[:, 1] / safe_x) + c_u
    v = f_v * (-cam[:, 2] / safe_x) + c_v
    outside = all_front & (
        (np.maximum.reduceat(u, first) < 0)
        | (np.minimum.reduceat(u, first) > width)
        | (np.maximum.reduceat(v, first) < 0)
        | (np.minimum.reduceat(v, first) > height)
    )
    depth = np.linalg.norm(view.anchors - camera.position, axis=1)[faces.group]
    secondary = np.where(view.upright, -depth, faces.layer.astype(np.float64))
    order = np.lexsort((faces.order, faces.group, secondary, view.upright))
    uv = np.stack([u, v], axis=1)
    starts = view.starts
    colors = view.colors
    for i in order[(visible & ~outside)[order]].tolist():
        a, b = starts[i], starts[i + 1]
        if all_front[i]:
            points = uv[a:b].ravel().tolist()
        else:
            points = _clip_and_project(cam[a:b].tolist(), f_u, f_v, c_u, c_v)
            if len(points) < 6:
                continue
        draw.polygon(points, fill=colors[i])
    return image


def _clip_and_project(
    points: list[list[float]], f_u: float, f_v: float, c_u: float, c_v: float
) -> list[float]:
    """Sutherland-Hodgman against the plane x = NEAR_M (camera frame), then the pinhole.

    Plain floats: these polygons are few and small, and numpy's per-call cost would dominate.
    """
    out: list[float] = []
    n = len(points)
    for i in range(n):
        p, q = points[i], points[(i + 1) % n]
        p_in, q_in = p[0] > NEAR_M, q[0] > NEAR_M
        if p_in:
            out += (f_u * -p[1] / p[0] + c_u, f_v * -p[2] / p[0] + c_v)
        if p_in != q_in:
            t = (NEAR_M - p[0]) / (q[0] - p[0])
            y = p[1] + t * (q[1] - p[1])
            z = p[2] + t * (q[2] - p[2])
            out += (f_u * -y / NEAR_M + c_u, f_v * -z / NEAR_M + c_v)
    return out


def encode_jpeg(image: Image.Image) -> bytes:
    buffer = io.BytesIO()
    image.save(buffer, format="JPEG", quality=JPEG_QUALITY)
    return buffer.getvalue()
