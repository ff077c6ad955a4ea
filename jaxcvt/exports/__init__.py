"""Decoded signal tables as input: CSV or Parquet exports of decoded J1939 and GNSS signals.

``read_table(path)`` returns a :class:`DecodedTable`, the CAN decoder's ``DecodedLog`` for a table,
so everything downstream (preprocessing, the estimate, the mode classifier) reads it as it reads
a decoded CAN log; ``open_signals(path)`` picks the table reader or the CAN decoder by content.
Naming forms and aliases: :mod:`jaxcvt.exports.names`, docs/formats.md ("Decoded tables as input").
"""

from jaxcvt.exports.table import (
    TABLE_FORMAT,
    TABLE_SIGNATURE,
    ColumnMap,
    DecodedTable,
    is_table,
    load_column_map,
    open_signals,
    read_table,
    sniff_table,
)

__all__ = [
    "TABLE_FORMAT",
    "TABLE_SIGNATURE",
    "ColumnMap",
    "DecodedTable",
    "is_table",
    "load_column_map",
    "open_signals",
    "read_table",
    "sniff_table",
]
