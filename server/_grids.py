"""Grids of values over a field, one way for every reader: the priority density sampled
as ``GET /density`` gives it (the console, a replay frame, the Foxglove channels) and a
grid's JSON."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from covcon import sim

__all__ = ["Grid", "grid_json", "sample_density"]

#: values ``(ny, nx)`` (row 0 at y0; NaN outside the free area) and their extent
#: ``(x0, y0, x1, y1)`` m
Grid = tuple[np.ndarray, tuple[float, float, float, float]]


def sample_density(dens: sim.Density, field: sim.Field, pixels: int) -> Grid:
    """``dens`` at the pixel centres of a grid over the field's bounding box (square
    pixels, ``pixels`` along the longer side; NaN outside the free area, read-only)."""
    import shapely

    x0, y0, x1, y1 = (float(v) for v in field.bounds)
    w, h = x1 - x0, y1 - y0
    d = max(w, h) / pixels
    nx, ny = max(1, round(w / d)), max(1, round(h / d))
    X, Y = np.meshgrid(x0 + (np.arange(nx) + 0.5) * w / nx, y0 + (np.arange(ny) + 0.5) * h / ny)
    v = np.asarray(dens(np.column_stack([X.ravel(), Y.ravel()])), dtype=float).reshape(ny, nx)
    inside = shapely.contains_xy(field.shape, X, Y) & np.isfinite(v)
    v = np.where(inside, v, np.nan)
    v.setflags(write=False)
    return v, (x0, y0, x1, y1)


def grid_json(values: np.ndarray, extent: Sequence[float], digits: int) -> dict[str, Any]:
    """A grid as ``GET /density`` (``GET /maps``) writes it: ``extent``, ``shape``, the
    values rounded to ``digits`` (NaN as null) and their ``max`` (at least 0)."""
    finite = np.isfinite(values)
    rows = np.round(values, digits).tolist()
    return {"extent": [float(x) for x in extent], "shape": list(values.shape),
            "values": [[None if x != x else x for x in row] for row in rows],
            "max": max(float(values[finite].max()), 0.0) if finite.any() else 0.0}
