"""OpenCV drawing shared by every task: the table, anti-aliased shapes, arrows, preview panels.

World coordinates are metres with y up, the table centred at the origin; images are RGB uint8 with
row 0 at the top. Shapes are drawn with sub-pixel precision (OpenCV's `shift`) and LINE_AA.
"""
from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np

SHIFT = 4  # fractional bits for sub-pixel drawing
SCALE = 1 << SHIFT
TABLE_RGB = (222, 204, 170)
RIM_RGB = (120, 90, 60)
FLOOR_RGB = (60, 60, 60)
PALETTE = [(230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180),
           (70, 240, 240), (240, 50, 230), (170, 110, 40), (128, 128, 0), (0, 0, 128)]


INVALID_RGB = (0, 0, 0)


def component_colors(labels: np.ndarray) -> np.ndarray:
    """(n, 3) uint8: a palette colour per valid-set component label, INVALID_RGB for -1 (outside)."""
    labels = np.asarray(labels)
    palette = np.asarray(PALETTE, np.uint8)
    return np.where((labels >= 0)[:, None], palette[np.maximum(labels, 0) % len(palette)], INVALID_RGB).astype(np.uint8)


def world_to_pixel(xy: np.ndarray, view_half: float, size: int) -> np.ndarray:
    """Metres (..., 2) -> fixed-point pixel coordinates (..., 2) int32 for OpenCV's shift drawing."""
    xy = np.asarray(xy, dtype=np.float64)
    px = (xy[..., 0] / view_half + 1.0) * 0.5 * size
    py = (1.0 - xy[..., 1] / view_half) * 0.5 * size
    return np.round(np.stack([px, py], axis=-1) * SCALE).astype(np.int32)


@lru_cache(maxsize=32)
def _table(size: int, view_half: float, table_half: float) -> np.ndarray:
    img = np.empty((size, size, 3), np.uint8)
    img[:] = FLOOR_RGB
    corners = world_to_pixel(np.array([[-table_half, table_half], [table_half, -table_half]]), view_half, size)
    cv2.rectangle(img, tuple(corners[0]), tuple(corners[1]), TABLE_RGB, -1, cv2.LINE_AA, SHIFT)
    cv2.rectangle(img, tuple(corners[0]), tuple(corners[1]), RIM_RGB, max(1, size // 64), cv2.LINE_AA, SHIFT)
    img.setflags(write=False)
    return img


def table_image(size: int, view_half: float, table_half: float) -> np.ndarray:
    """A fresh copy of the empty table seen from above."""
    return _table(int(size), float(view_half), float(table_half)).copy()


def disc(img: np.ndarray, center_px: np.ndarray, radius: float, view_half: float, rgb) -> None:
    r = int(round(radius / view_half * 0.5 * img.shape[0] * SCALE))
    cv2.circle(img, (int(center_px[0]), int(center_px[1])), max(r, 1), rgb, -1, cv2.LINE_AA, SHIFT)


def ring(img: np.ndarray, center_px: np.ndarray, radius: float, view_half: float, rgb, thickness: int = 1) -> None:
    """A circle's outline of world radius `radius` (m)."""
    r = int(round(radius / view_half * 0.5 * img.shape[0] * SCALE))
    cv2.circle(img, (int(center_px[0]), int(center_px[1])), max(r, 1), rgb, thickness, cv2.LINE_AA, SHIFT)


def polyline(img: np.ndarray, points_px: np.ndarray, thickness: int, rgb) -> None:
    cv2.polylines(img, [points_px.reshape(-1, 1, 2)], False, rgb, thickness, cv2.LINE_AA, SHIFT)


def stroke_outline(points: np.ndarray, half_width: float) -> np.ndarray:
    """Closed outlines (N, 2Q, 2) of polylines `points` (N, Q, 2) widened by `half_width` on each side.

    For `fill_polygon`: one filled polygon per stroke is several times faster than OpenCV's thick
    anti-aliased polylines, and it has the true width at any image size.
    """
    pts = np.asarray(points, dtype=np.float64)
    tangent = np.gradient(pts, axis=1)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=2, keepdims=True), 1e-12)
    offset = half_width * np.stack([-tangent[..., 1], tangent[..., 0]], axis=-1)
    return np.concatenate([pts + offset, (pts - offset)[:, ::-1]], axis=1)


def fill_polygon(img: np.ndarray, points_px: np.ndarray, rgb) -> None:
    """A filled anti-aliased polygon; `points_px` (Q, 2) from world_to_pixel."""
    cv2.fillPoly(img, [points_px.reshape(-1, 1, 2)], rgb, cv2.LINE_AA, SHIFT)


def arrow(img: np.ndarray, tail_px: np.ndarray, head_px: np.ndarray, rgb, thickness: int = 1) -> None:
    cv2.arrowedLine(img, (int(tail_px[0]), int(tail_px[1])), (int(head_px[0]), int(head_px[1])), rgb,
                    thickness, cv2.LINE_AA, SHIFT, 0.25)


def arrows(img: np.ndarray, tails: np.ndarray, heads: np.ndarray, view_half: float, colors) -> np.ndarray:
    """Arrows from world points `tails` to `heads` (n, 2) m, one colour each, drawn onto `img`."""
    size = img.shape[0]
    for tail, head, rgb in zip(world_to_pixel(tails, view_half, size), world_to_pixel(heads, view_half, size), colors):
        arrow(img, tail, head, tuple(int(c) for c in rgb))
    return img


def scatter_panel(points: np.ndarray, low, high, size: int = 256, colors=None, title: str = "",
                  labels: tuple[str, str] = ("", "")) -> np.ndarray:
    """A 2-D scatter of `points` (n, 2) over the box [low, high], as an RGB image."""
    img = np.full((size, size, 3), 255, np.uint8)
    low, high = np.asarray(low, float), np.asarray(high, float)
    pts = np.asarray(points, float)
    u = (pts - low) / (high - low)
    px = np.stack([u[:, 0] * (size - 1), (1 - u[:, 1]) * (size - 1)], axis=1)
    px = np.round(px).astype(int)
    keep = (px >= 0).all(1) & (px < size).all(1)
    if colors is None:
        colors = np.tile(np.array([[0, 90, 200]], np.uint8), (len(pts), 1))
    colors = np.asarray(colors, np.uint8)
    img[px[keep, 1], px[keep, 0]] = colors[keep]
    cv2.rectangle(img, (0, 0), (size - 1, size - 1), (0, 0, 0), 1)
    put_text(img, title, (4, 14))
    put_text(img, labels[0], (4, size - 6))
    if labels[1]:
        put_text(img, labels[1], (size - 8 * len(labels[1]) - 4, size - 6))
    return img


def put_text(img: np.ndarray, text: str, origin, scale: float = 0.4) -> None:
    if text:
        cv2.putText(img, text, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)


def tile(panels: list[np.ndarray], columns: int, pad: int = 4) -> np.ndarray:
    """Panels of equal height laid out in a grid on white."""
    h = max(p.shape[0] for p in panels)
    w = max(p.shape[1] for p in panels)
    rows = (len(panels) + columns - 1) // columns
    out = np.full((rows * (h + pad) + pad, columns * (w + pad) + pad, 3), 255, np.uint8)
    for k, p in enumerate(panels):
        r, c = divmod(k, columns)
        y, x = pad + r * (h + pad), pad + c * (w + pad)
        out[y:y + p.shape[0], x:x + p.shape[1]] = p
    return out


def enlarge(img: np.ndarray, size: int) -> np.ndarray:
    return cv2.resize(img, (size, size), interpolation=cv2.INTER_NEAREST)


def write_png(path, rgb: np.ndarray) -> None:
    """Encode in memory, then write atomically (a full disk is one error line, never a partial PNG)."""
    from ndiv_data.errors import NdivError
    from ndiv_data.io.atomic import write_bytes_atomic

    ok, data = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise NdivError(f"cannot encode image {path}")
    write_bytes_atomic(path, data.tobytes())
