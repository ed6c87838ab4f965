"""Priority densities phi(q) >= 0 over the field (docs/model.md section 1).

Every density can
- evaluate itself at points (``density(points) -> (M,)``),
- integrate itself over a field (obstacles removed),
- give exact per-pixel moments on a raster grid (:meth:`pixel_moments`), which the raster
  partition accumulates, so raster error comes only from pixels that straddle a cell
  boundary, never from sampling the density.
Uniform and Gaussian mixtures also integrate exactly over polygons (:meth:`polygon_moments`),
which the exact Voronoi path uses.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol, runtime_checkable

import numpy as np
from scipy.special import erf, erfc

from ._field import Field
from ._gauss import gaussian_polygon_moments
from ._grid import RasterGrid, field_coverage
from ._vocab import NORMALISATIONS, Normalisation

__all__ = ["Density", "GaussianMixture", "GridDensity", "PixelMoments", "Uniform"]

_SQRT2 = math.sqrt(2.0)
_SQRT_PI_2 = math.sqrt(math.pi / 2.0)


@dataclass(frozen=True, eq=False)
class PixelMoments:
    """Exact moments of a density over each pixel of a grid, clipped to the field.

    ``mass (ny, nx)`` = int_pixel phi; ``cx, cy (ny, nx)`` the pixel's density centroid;
    ``inertia (ny, nx)`` = int_pixel ||q - c||^2 phi (about that centroid), so that the
    second moment of a set of pixels about any point p is sum(mass ||c - p||^2 + inertia)
    without cancellation. ``inside (ny, nx)`` marks pixels with any free area.
    """

    mass: np.ndarray
    cx: np.ndarray
    cy: np.ndarray
    inertia: np.ndarray
    inside: np.ndarray

    @cached_property
    def total(self) -> float:
        """int phi over the field (the sum of ``mass``; each partition needs it)."""
        return float(self.mass.sum())


@runtime_checkable
class Density(Protocol):
    """What the partition engine needs from a priority density."""

    def __call__(self, points: np.ndarray) -> np.ndarray: ...

    def integrate(self, field: Field) -> float: ...

    def pixel_moments(self, field: Field, grid: RasterGrid) -> PixelMoments: ...


def _interval_moments(a: np.ndarray, b: np.ndarray, mu: float, s: float,
                      c: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """1-D moments of exp(-(x-mu)^2 / (2 s^2)) over [a, b] about the points c.

    Returns ``(int g, int (x-c) g, int (x-c)^2 g)``, each shaped like ``a``. The erf
    difference is taken on the tail side (erfc) so far-tail intervals keep their digits.
    """
    ua, ub = (a - mu) / s, (b - mu) / s
    za, zb = ua / _SQRT2, ub / _SQRT2
    right = za > 0
    left = zb < 0
    diff = erf(zb) - erf(za)
    diff = np.where(right, erfc(za) - erfc(zb), diff)
    diff = np.where(left, erfc(-zb) - erfc(-za), diff)
    ga, gb = np.exp(-0.5 * ua * ua), np.exp(-0.5 * ub * ub)
    i0 = s * _SQRT_PI_2 * diff                       # int g
    i1 = s * s * (ga - gb)                           # int (x - mu) g
    i2 = s**3 * (ua * ga - ub * gb + _SQRT_PI_2 * diff)  # int (x - mu)^2 g
    d = mu - c
    return i0, i1 + d * i0, i2 + 2 * d * i1 + d * d * i0


def _finish(field: Field, grid: RasterGrid, m: np.ndarray, mx: np.ndarray, my: np.ndarray,
            mqq: np.ndarray) -> PixelMoments:
    """Turn local (about pixel centres) moments into PixelMoments clipped to the field."""
    xc, yc = grid.centers()
    with np.errstate(invalid="ignore", divide="ignore"):
        ox = np.where(m > 0, mx / m, 0.0)
        oy = np.where(m > 0, my / m, 0.0)
    inertia = np.maximum(mqq - m * (ox * ox + oy * oy), 0.0)
    cx = xc[None, :] + ox
    cy = yc[:, None] + oy
    frac, fcx, fcy = field_coverage(field, grid)
    partial = frac < 1.0
    if partial.any():
        # Boundary pixels: density integral scaled by the covered fraction, centroid of the
        # covered area (first-order accurate; only these few pixels are approximated).
        m = m * frac
        inertia = inertia * frac
        cx = np.where(partial, fcx, cx)
        cy = np.where(partial, fcy, cy)
    return PixelMoments(mass=m, cx=cx, cy=cy, inertia=inertia, inside=frac > 0)


# Densities are immutable, so their pixel moments are cached per instance (weakly, so a
# density dropped by the caller frees its rasters) and per (field, grid).
_PIXEL_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _cached_pixel_moments(density, field: Field, grid: RasterGrid) -> PixelMoments:
    per = _PIXEL_CACHE.setdefault(density, {})
    key = (field, grid)
    out = per.get(key)
    if out is None:
        if len(per) >= 4:
            per.clear()
        out = density._pixel_moments(field, grid)
        for a in (out.mass, out.cx, out.cy, out.inertia, out.inside):
            a.setflags(write=False)
        per[key] = out
    return out


def _polygon_shoelace(vertices: np.ndarray, offsets: np.ndarray, ref: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area, int (q - ref) dq and int ||q - ref||^2 dq of CCW polygons (exact)."""
    counts = np.diff(offsets)
    owner = np.repeat(np.arange(len(counts)), counts)
    v = vertices - ref[owner]
    nxt = np.arange(len(v)) + 1
    nxt[offsets[1:] - 1] = offsets[:-1]
    x0, y0 = v[:, 0], v[:, 1]
    x1, y1 = v[nxt, 0], v[nxt, 1]
    cr = x0 * y1 - x1 * y0
    n = len(counts)
    area = np.bincount(owner, cr, n) / 2.0
    fx = np.bincount(owner, (x0 + x1) * cr, n) / 6.0
    fy = np.bincount(owner, (y0 + y1) * cr, n) / 6.0
    s2 = np.bincount(owner, (x0 * x0 + x0 * x1 + x1 * x1 + y0 * y0 + y0 * y1 + y1 * y1) * cr,
                     n) / 12.0
    return area, np.stack([fx, fy], axis=1), s2


@dataclass(frozen=True, eq=False)
class Uniform:
    """phi(q) = ``value`` everywhere in the field (default 1)."""

    value: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.value) and self.value > 0):
            raise ValueError(f"Uniform.value must be finite and > 0, got {self.value!r}")

    def __call__(self, points: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        return np.full(len(pts), float(self.value))

    def integrate(self, field: Field) -> float:
        return float(self.value) * field.area

    def polygon_moments(self, vertices: np.ndarray, offsets: np.ndarray, ref: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact ``(M (C,), int (q - ref) phi (C, 2), int ||q - ref||^2 phi (C,))`` per polygon."""
        a, f, s = _polygon_shoelace(vertices, offsets, ref)
        return self.value * a, self.value * f, self.value * s

    def pixel_moments(self, field: Field, grid: RasterGrid) -> PixelMoments:
        return _cached_pixel_moments(self, field, grid)

    def _pixel_moments(self, field: Field, grid: RasterGrid) -> PixelMoments:
        shape = grid.shape
        a = grid.dx * grid.dx * self.value
        m = np.full(shape, a)
        z = np.zeros(shape)
        return _finish(field, grid, m, z, z, np.full(shape, a * grid.dx**2 / 6.0))


@dataclass(frozen=True, eq=False)
class GaussianMixture:
    """Sum of isotropic Gaussian peaks [3.14, 3.15, 4.12, 5.15, 6.9].

    phi(q) = sum_k w_k c_k exp(-||q - mu_k||^2 / (2 sigma_k^2)) with
    ``normalisation="source"``: c_k = 1 / (sigma_k sqrt(2 pi)), the 1-D factor the source
    prints (docs/model.md A1; it only scales H and the masses), or ``"pdf"``:
    c_k = 1 / (2 pi sigma_k^2), so each peak integrates to w_k over the plane.

    Parameters
    ----------
    means: ``(K, 2)`` peak centres, metres.
    sigma: one spread for every peak, metres (or give ``sigmas``, ``(K,)``).
    weights: ``(K,)`` peak weights >= 0 (default all 1).
    """

    means: tuple[tuple[float, float], ...]
    sigma: float | None = None
    sigmas: tuple[float, ...] | None = None
    weights: tuple[float, ...] | None = None
    normalisation: Normalisation = "source"

    def __post_init__(self) -> None:
        mu = np.asarray(self.means, dtype=np.float64)
        if mu.ndim == 1 and mu.size == 2:
            mu = mu[None, :]
        if mu.ndim != 2 or mu.shape[1] != 2 or len(mu) == 0:
            raise ValueError(f"GaussianMixture.means must have shape (K, 2), got {mu.shape}")
        if not np.all(np.isfinite(mu)):
            raise ValueError("GaussianMixture.means contain NaN or infinity")
        k = len(mu)
        if (self.sigma is None) == (self.sigmas is None):
            raise ValueError("GaussianMixture: give exactly one of sigma or sigmas")
        s = (np.full(k, float(self.sigma)) if self.sigma is not None
             else np.asarray(self.sigmas, dtype=np.float64).reshape(-1))
        if s.shape != (k,):
            raise ValueError(f"GaussianMixture.sigmas must have shape ({k},), got {s.shape}")
        if not np.all(np.isfinite(s)) or np.any(s < 1e-9):
            raise ValueError("GaussianMixture.sigma must be finite and >= 1e-9 m")
        w = (np.ones(k) if self.weights is None
             else np.asarray(self.weights, dtype=np.float64).reshape(-1))
        if w.shape != (k,):
            raise ValueError(f"GaussianMixture.weights must have shape ({k},), got {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0) or not np.any(w > 0):
            raise ValueError("GaussianMixture.weights must be finite, >= 0, not all 0")
        if self.normalisation not in NORMALISATIONS:
            raise ValueError(
                f"GaussianMixture.normalisation must be 'source' or 'pdf', "
                f"got {self.normalisation!r}")
        object.__setattr__(self, "means", tuple((float(x), float(y)) for x, y in mu))
        if self.sigma is None:
            object.__setattr__(self, "sigmas", tuple(float(v) for v in s))
        else:
            object.__setattr__(self, "sigma", float(self.sigma))
        if self.weights is not None:
            object.__setattr__(self, "weights", tuple(float(v) for v in w))

    # --- arrays ---------------------------------------------------------------
    @property
    def mu(self) -> np.ndarray:
        """Peak centres ``(K, 2)``."""
        return np.array(self.means, dtype=np.float64)

    @property
    def sigma_k(self) -> np.ndarray:
        """Peak spreads ``(K,)``."""
        k = len(self.means)
        return np.full(k, self.sigma) if self.sigma is not None else np.array(self.sigmas)

    @property
    def weight_k(self) -> np.ndarray:
        """Peak weights ``(K,)``."""
        return np.ones(len(self.means)) if self.weights is None else np.array(self.weights)

    @property
    def coefficient_k(self) -> np.ndarray:
        """w_k c_k: the factor in front of each unnormalised exponential ``(K,)``."""
        s = self.sigma_k
        c = 1.0 / (s * math.sqrt(2 * math.pi)) if self.normalisation == "source" \
            else 1.0 / (2 * math.pi * s * s)
        return self.weight_k * c

    # --- Density protocol -----------------------------------------------------
    def __call__(self, points: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        out = np.zeros(len(pts))
        for mu, s, c in zip(self.mu, self.sigma_k, self.coefficient_k, strict=True):
            d2 = np.sum((pts - mu) ** 2, axis=1)
            out += c * np.exp(-d2 / (2 * s * s))
        return out

    def polygon_moments(self, vertices: np.ndarray, offsets: np.ndarray, ref: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact ``(M (C,), int (q - ref) phi (C, 2), int ||q - ref||^2 phi (C,))`` per polygon.

        Edge-wise closed forms with Owen's T (docs/model.md 9), with a quadrature fallback for
        far-tail cells; ``ref (C, 2)`` is one reference point per polygon.
        """
        n = len(offsets) - 1
        mass = np.zeros(n)
        first = np.zeros((n, 2))
        second = np.zeros(n)
        for mu, s, c in zip(self.mu, self.sigma_k, self.coefficient_k, strict=True):
            m0, m1, m2 = gaussian_polygon_moments(vertices, offsets, mu, float(s))
            d = mu[None, :] - ref  # shift moments from mu to ref
            mass += c * m0
            first += c * (m1 + d * m0[:, None])
            second += c * (m2 + 2 * np.sum(d * m1, axis=1) + np.sum(d * d, axis=1) * m0)
        return mass, first, second

    def integrate(self, field: Field) -> float:
        polys = [field.vertices, *field.obstacle_vertices]
        verts = np.concatenate(polys)
        offsets = np.cumsum([0] + [len(p) for p in polys])
        m, _, _ = self.polygon_moments(verts, offsets, np.zeros((len(polys), 2)))
        return float(m[0] - m[1:].sum())

    def pixel_moments(self, field: Field, grid: RasterGrid) -> PixelMoments:
        return _cached_pixel_moments(self, field, grid)

    def _pixel_moments(self, field: Field, grid: RasterGrid) -> PixelMoments:
        xe, ye = grid.x_edges(), grid.y_edges()
        xc, yc = grid.centers()
        m = np.zeros(grid.shape)
        mx = np.zeros(grid.shape)
        my = np.zeros(grid.shape)
        mqq = np.zeros(grid.shape)
        for mu, s, c in zip(self.mu, self.sigma_k, self.coefficient_k, strict=True):
            x0, x1, x2 = _interval_moments(xe[:-1], xe[1:], mu[0], s, xc)
            y0, y1, y2 = _interval_moments(ye[:-1], ye[1:], mu[1], s, yc)
            # Separable: the 2-D pixel integral is a product of 1-D integrals.
            m += c * np.outer(y0, x0)
            mx += c * np.outer(y0, x1)
            my += c * np.outer(y1, x0)
            mqq += c * (np.outer(y0, x2) + np.outer(y2, x0))
        return _finish(field, grid, m, mx, my, mqq)


def _overlap_moments(edges_d: np.ndarray, edges_p: np.ndarray, centers_p: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Overlap of pixel intervals with density cells along one axis.

    Returns ``O0, O1, O2 (n_p, n_d)``: int over the overlap of 1, (x - c_p), (x - c_p)^2.
    """
    lo = np.maximum(edges_p[:-1, None], edges_d[None, :-1])
    hi = np.minimum(edges_p[1:, None], edges_d[None, 1:])
    hi = np.maximum(hi, lo)
    a, b = lo - centers_p[:, None], hi - centers_p[:, None]
    return b - a, (b * b - a * a) / 2.0, (b**3 - a**3) / 3.0


@dataclass(frozen=True, eq=False)
class GridDensity:
    """Piecewise-constant density on a regular grid (probability maps of chapter 6).

    ``values (ny, nx)`` >= 0: value of cell ``(iy, ix)`` covering
    ``[x0 + ix*(x1-x0)/nx, ...]``; row 0 at ``y0``. ``bounds = (x0, y0, x1, y1)`` in metres.
    Zero outside the bounds. The array is copied and frozen.
    """

    values: np.ndarray
    bounds: tuple[float, float, float, float]

    def __post_init__(self) -> None:
        v = np.array(self.values, dtype=np.float64, copy=True)
        if v.ndim != 2 or v.size == 0:
            raise ValueError(f"GridDensity.values must be a non-empty 2-D array, got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("GridDensity.values contain NaN or infinity")
        if np.any(v < 0):
            raise ValueError("GridDensity.values must be >= 0")
        b = tuple(float(x) for x in self.bounds)
        if len(b) != 4 or not all(math.isfinite(x) for x in b) or not (b[2] > b[0] and b[3] > b[1]):
            raise ValueError(f"GridDensity.bounds must be finite (x0, y0, x1, y1) with x1 > x0, "
                             f"y1 > y0, got {self.bounds!r}")
        v.setflags(write=False)
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "bounds", b)

    def _edges(self) -> tuple[np.ndarray, np.ndarray]:
        ny, nx = self.values.shape
        x0, y0, x1, y1 = self.bounds
        return np.linspace(x0, x1, nx + 1), np.linspace(y0, y1, ny + 1)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        ny, nx = self.values.shape
        x0, y0, x1, y1 = self.bounds
        ix = np.floor((pts[:, 0] - x0) / (x1 - x0) * nx).astype(np.int64)
        iy = np.floor((pts[:, 1] - y0) / (y1 - y0) * ny).astype(np.int64)
        # Points on the far edges belong to the last cell.
        ix = np.where(pts[:, 0] == x1, nx - 1, ix)
        iy = np.where(pts[:, 1] == y1, ny - 1, iy)
        ok = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        out = np.zeros(len(pts))
        out[ok] = self.values[iy[ok], ix[ok]]
        return out

    def integrate(self, field: Field) -> float:
        import shapely

        xe, ye = self._edges()
        X0, Y0 = np.meshgrid(xe[:-1], ye[:-1])
        X1, Y1 = np.meshgrid(xe[1:], ye[1:])
        nz = self.values > 0
        boxes = shapely.box(X0[nz], Y0[nz], X1[nz], Y1[nz])
        area = shapely.area(shapely.intersection(boxes, field.shape))
        return float(np.dot(area, self.values[nz]))

    def pixel_moments(self, field: Field, grid: RasterGrid) -> PixelMoments:
        return _cached_pixel_moments(self, field, grid)

    def _pixel_moments(self, field: Field, grid: RasterGrid) -> PixelMoments:
        xe, ye = self._edges()
        xc, yc = grid.centers()
        ox0, ox1, ox2 = _overlap_moments(xe, grid.x_edges(), xc)
        oy0, oy1, oy2 = _overlap_moments(ye, grid.y_edges(), yc)
        v = self.values
        vx0 = v @ ox0.T
        m = oy0 @ vx0
        mx = oy0 @ (v @ ox1.T)
        my = oy1 @ vx0
        mqq = oy0 @ (v @ ox2.T) + oy2 @ vx0
        return _finish(field, grid, m, mx, my, mqq)
