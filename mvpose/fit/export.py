"""Moved to :mod:`mvpose.export` (one module per format); kept for the old imports."""
from __future__ import annotations

from ..export.csv import csv_text, read_csv, write_csv
from ..export.trc import read_trc, trc_text, write_trc

__all__ = ["csv_text", "read_csv", "write_csv", "read_trc", "trc_text", "write_trc"]
