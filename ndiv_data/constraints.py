"""Hidden valid sets as data: region families with exact membership and a component label.

A region is a union of K pairwise-separated cells; `component(actions)` returns the cell index of
each action (or -1 outside), so validity, mode coverage and the dense file's per-row labels all come
from one function. Parameters are plain arrays, stored per state under `constraint/params/` of a
dense file (specs/dataset.md) and documented formula by formula in specs/tasks.md.
Pure NumPy: importable by the trainer and by readers without Warp.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage

TWO_PI = 2.0 * np.pi


def _wrap(angle: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Angle shifted into [start, start + 2 pi)."""
    return start + np.mod(angle - start, TWO_PI)


@dataclass(frozen=True)
class AnnularSectors:
    """Cells {a : r_lo <= |a - center| <= r_hi, angle(a - center) in [theta_lo, theta_hi]} in action dims 0, 1.

    `sectors` is (K, 4): r_lo, r_hi, theta_lo, theta_hi (radians, theta_lo in [-pi, pi), theta_hi >
    theta_lo, so a sector may wrap through pi).
    """

    center: np.ndarray
    sectors: np.ndarray
    family: str = field(default="annular_sectors", init=False)

    @property
    def num_components(self) -> int:
        return len(self.sectors)

    def component(self, action: np.ndarray) -> np.ndarray:
        d = np.asarray(action, dtype=np.float64)[:, :2] - np.asarray(self.center, dtype=np.float64)
        r = np.hypot(d[:, 0], d[:, 1])[:, None]
        theta = np.arctan2(d[:, 1], d[:, 0])[:, None]
        r_lo, r_hi, t_lo, t_hi = (np.asarray(self.sectors, dtype=np.float64)[None, :, j] for j in range(4))
        inside = (r >= r_lo) & (r <= r_hi) & (_wrap(theta, t_lo) <= t_hi)
        return _first_true(inside)

    def params(self) -> dict:
        return {"center": np.asarray(self.center, np.float32), "sectors": np.asarray(self.sectors, np.float32)}


@dataclass(frozen=True)
class Boxes:
    """Cells {a : low_k <= a <= high_k} (K, A); dims with period > 0 wrap (angles), into [low, low + period)."""

    low: np.ndarray
    high: np.ndarray
    period: np.ndarray
    family: str = field(default="boxes", init=False)

    @property
    def num_components(self) -> int:
        return len(self.low)

    def component(self, action: np.ndarray) -> np.ndarray:
        a = np.asarray(action, dtype=np.float64)[:, None, :]
        low = np.asarray(self.low, dtype=np.float64)[None]
        high = np.asarray(self.high, dtype=np.float64)[None]
        period = np.asarray(self.period, dtype=np.float64)
        wrapped = np.where(period > 0, low + np.mod(a - low, np.where(period > 0, period, 1.0)), a)
        inside = np.all((wrapped >= low) & (wrapped <= high), axis=2)
        return _first_true(inside)

    def params(self) -> dict:
        return {k: np.asarray(getattr(self, k), np.float32) for k in ("low", "high", "period")}


@dataclass(frozen=True)
class BoxesKeepOut(Boxes):
    """`Boxes` on the action, plus keep-out discs that the simulated outcome must stay out of.

    `keepout` is (D, 3): centre x, y and radius (m) of discs on the table. `component` is the action
    part only; a task checks the discs on the outcome after simulation (`outside_discs`), so a valid
    action lies in a cell and its outcome avoids every disc.
    """

    keepout: np.ndarray
    family: str = field(default="boxes_keepout", init=False)

    def params(self) -> dict:
        return super().params() | {"keepout": np.asarray(self.keepout, np.float32)}


def keepout_disc(state: np.ndarray, points: np.ndarray, half_extent: float, radius: tuple[float, float],
                 gap: tuple[float, float]) -> np.ndarray:
    """A keep-out disc (x, y, r) on the table [-half_extent, half_extent]^2: radius uniform in `radius`, its
    edge between gap[0] and gap[1] m from the nearest of `points` (Q, 2), uniform otherwise.

    Drawn from a generator seeded by the first 8 bytes (little-endian) of the SHA-256 of the state's
    float32 bytes: a function of the state alone, so checking an outcome needs nothing but its state.
    """
    digest = hashlib.sha256(np.asarray(state, np.float32).tobytes()).digest()
    rng = np.random.default_rng(int.from_bytes(digest[:8], "little"))
    points = np.asarray(points, np.float64)
    for _ in range(10_000):
        r = rng.uniform(*radius)
        centre = rng.uniform(-half_extent + r, half_extent - r, 2)
        edge = np.linalg.norm(points - centre, axis=1).min() - r
        if gap[0] <= edge <= gap[1]:
            return np.array([centre[0], centre[1], r], np.float32)
    raise ValueError("no room for a keep-out disc on the table")


def keepout_rows(states: np.ndarray, keepout) -> np.ndarray:
    """keepout(state) -> (3,) for every row of `states` (N, S), as (N, 1, 3); computed once per distinct state."""
    found: dict[bytes, np.ndarray] = {}
    rows = np.asarray(states, np.float32)
    for row in rows:
        key = row.tobytes()
        if key not in found:
            found[key] = keepout(row)
    return np.stack([found[row.tobytes()] for row in rows])[:, None, :]


def outside_discs(points: np.ndarray, discs: np.ndarray, clearance: float = 0.0) -> np.ndarray:
    """(N,) bool: every point of row n (points (N, Q, 2)) keeps `clearance` away from the discs (N, D, 3)."""
    pts = np.asarray(points, np.float64)[:, :, None, :]
    discs = np.asarray(discs, np.float64)[:, None, :, :]
    dist = np.linalg.norm(pts - discs[..., :2], axis=-1)
    return np.all(dist >= discs[..., 2] + clearance, axis=(1, 2))


FAMILIES = {"annular_sectors": AnnularSectors, "boxes": Boxes, "boxes_keepout": BoxesKeepOut}


def _first_true(inside: np.ndarray) -> np.ndarray:
    hit = inside.any(axis=1)
    return np.where(hit, inside.argmax(axis=1), -1).astype(np.int16)


def contains(region, action: np.ndarray) -> np.ndarray:
    return region.component(action) >= 0


def region_from_params(family: str, params: dict):
    if family not in FAMILIES:
        raise ValueError(f"unknown constraint family {family!r} (known: {', '.join(FAMILIES)})")
    return FAMILIES[family](**{k: np.asarray(v) for k, v in params.items()})


def region_from_group(group, state_row: int):
    """Rebuild the region of one state from a dense file's `constraint` group (h5py.Group)."""
    family = group.attrs["family"]
    family = family.decode() if isinstance(family, bytes) else family
    params = {name: group["params"][name][state_row] for name in group["params"]}
    return region_from_params(family, params)


def stack_params(regions: list) -> dict:
    """Per-state parameters stacked on a leading state axis, as stored in `constraint/params/`."""
    names = regions[0].params().keys()
    return {name: np.stack([r.params()[name] for r in regions]) for name in names}


def count_components(region, low, high, resolution: int = 256, periodic=None) -> int:
    """Connected components of the valid set, measured on a grid over the box [low, high].

    An independent check of `num_components`: cells that touch would merge here. `periodic` marks
    dims whose two grid ends are neighbours.
    """
    low, high = np.asarray(low, float), np.asarray(high, float)
    dims = len(low)
    axes = [low[d] + (np.arange(resolution) + 0.5) * (high[d] - low[d]) / resolution for d in range(dims)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, dims)
    mask = contains(region, grid).reshape((resolution,) * dims)
    labels, count = ndimage.label(mask, structure=ndimage.generate_binary_structure(dims, dims))
    parent = list(range(count + 1))

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    merged = 0
    for d in np.flatnonzero(periodic if periodic is not None else np.zeros(dims, bool)):
        first, last = np.take(labels, 0, axis=d), np.take(labels, -1, axis=d)
        for a, b in zip(first.ravel(), last.ravel()):
            if a and b:
                ra, rb = root(int(a)), root(int(b))
                if ra != rb:
                    parent[ra] = rb
                    merged += 1
    return int(count - merged)
