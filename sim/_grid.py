"""Raster geometry shared by the raster partition, densities and views."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import shapely

from ._field import Field

__all__ = ["RasterGrid", "field_coverage"]


@dataclass(frozen=True)
class RasterGrid:
    """A regular grid of square pixels.

    Pixel ``(iy, ix)`` covers ``[x0 + ix*dx, x0 + (ix+1)*dx] x [y0 + iy*dx, y0 + (iy+1)*dx]``;
    rows run along y (row 0 at ``y0``), columns along x. Lengths in metres.
    """

    x0: float
    y0: float
    dx: float
    nx: int
    ny: int

    @classmethod
    def for_field(cls, field: Field, resolution: int) -> RasterGrid:
        """Grid over the field's bounding box, ``resolution`` pixels along its longer side."""
        if int(resolution) != resolution or resolution < 2:
            raise ValueError(f"resolution must be an integer >= 2, got {resolution!r}")
        resolution = int(resolution)
        if resolution > 8192:
            raise ValueError(f"resolution must be <= 8192, got {resolution}")
        x0, y0, x1, y1 = field.bounds
        dx = max(x1 - x0, y1 - y0) / resolution
        nx = max(1, round((x1 - x0) / dx))
        ny = max(1, round((y1 - y0) / dx))
        # Stretch a hair so the grid covers the box exactly along the longer side.
        return cls(x0=x0, y0=y0, dx=dx, nx=int(nx), ny=int(ny))

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``."""
        return (self.ny, self.nx)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x0, y0, x1, y1)`` of the whole grid."""
        return (self.x0, self.y0, self.x0 + self.nx * self.dx, self.y0 + self.ny * self.dx)

    def x_edges(self) -> np.ndarray:
        """Column edges ``(nx + 1,)``."""
        return self.x0 + self.dx * np.arange(self.nx + 1)

    def y_edges(self) -> np.ndarray:
        """Row edges ``(ny + 1,)``."""
        return self.y0 + self.dx * np.arange(self.ny + 1)

    def centers(self) -> tuple[np.ndarray, np.ndarray]:
        """Pixel centres: ``xc (nx,)``, ``yc (ny,)``."""
        return (self.x0 + self.dx * (np.arange(self.nx) + 0.5),
                self.y0 + self.dx * (np.arange(self.ny) + 0.5))


@lru_cache(maxsize=32)
def field_coverage(field: Field, grid: RasterGrid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fraction of each pixel inside the field's free area, and that part's centroid.

    Returns ``frac (ny, nx)`` in [0, 1] and ``cx, cy (ny, nx)``: the centroid of the covered
    part of each pixel (the pixel centre where it is fully covered or not at all). Only
    pixels within half a diagonal of a boundary are clipped exactly (shapely); the rest are
    classified by their centre. Cached per (field, grid); the arrays are read-only.
    """
    xc, yc = grid.centers()
    X, Y = np.meshgrid(xc, yc)
    cx, cy = X.copy(), Y.copy()
    x0, y0, x1, y1 = field.bounds
    ex0, ey0, ex1, ey1 = grid.extent
    h = 1e-9 * grid.dx
    axis_box = (len(field.polygon) == 4 and not field.obstacles
                and abs(field.outer_shape.area - (x1 - x0) * (y1 - y0)) <= 1e-12 * field.area
                and abs(ex0 - x0) < h and abs(ey0 - y0) < h and abs(ex1 - x1) < h
                and abs(ey1 - y1) < h)
    if axis_box:
        frac = np.ones(grid.shape)
    else:
        shape = field.shape
        shapely.prepare(shape)
        frac = shapely.contains_xy(shape, X.ravel(), Y.ravel()).reshape(grid.shape).astype(float)
        boundary = shape.boundary
        d = shapely.distance(boundary, shapely.points(X.ravel(), Y.ravel())).reshape(grid.shape)
        near = np.flatnonzero(d.ravel() < grid.dx * 0.7072)
        if near.size:
            bx, by = X.ravel()[near], Y.ravel()[near]
            half = 0.5 * grid.dx
            boxes = shapely.box(bx - half, by - half, bx + half, by + half)
            parts = shapely.intersection(boxes, shape)
            area = shapely.area(parts) / grid.dx**2
            has = area > 0
            cent = shapely.get_coordinates(shapely.centroid(parts[has]))
            frac.ravel()[near] = np.clip(area, 0.0, 1.0)
            cx.ravel()[near[has]] = cent[:, 0]
            cy.ravel()[near[has]] = cent[:, 1]
    for a in (frac, cx, cy):
        a.setflags(write=False)
    return frac, cx, cy
