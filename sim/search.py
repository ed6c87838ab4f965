"""Cooperative search with probability maps (chapter 6): map grid and Bayes updates
(6.3.1), footprints, the look-ahead DP [6.2]-[6.4] with its presence look-up table, one
search step, and the priority the maps induce [6.6]-[6.7]. Pure functions of frozen values
(see :mod:`sim._search` for the readings taken)."""

from . import _search
from ._search import *  # noqa: F403 (the public names are _search.__all__)

__all__ = list(_search.__all__)
