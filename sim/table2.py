"""Table 2 of chapter 6 (Fig. 6.5): every communication-range variant and the no-search
baseline over the same seeds, H with the exact priority at the report times beside the
source's rows, and the relative gain of search."""

from ._table2 import SOURCE_TABLE2, SOURCE_TIMES, TABLE2_VARIANTS, sweep_table2, table2

__all__ = ["SOURCE_TABLE2", "SOURCE_TIMES", "TABLE2_VARIANTS", "sweep_table2", "table2"]
