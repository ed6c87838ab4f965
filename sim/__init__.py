"""CovCon's coverage engine: fields, priority densities and partitions.

The public API is what this module re-exports; everything in ``sim._*`` is private.
"""

from ._cells import Cells, PartitionKind
from ._density import Density, GaussianMixture, GridDensity, PixelMoments, Uniform
from ._field import Field
from ._grid import RasterGrid
from ._partition import DEFAULT_RESOLUTION, partition

__all__ = [
    "DEFAULT_RESOLUTION",
    "Cells",
    "Density",
    "Field",
    "GaussianMixture",
    "GridDensity",
    "PartitionKind",
    "PixelMoments",
    "RasterGrid",
    "Uniform",
    "partition",
]
