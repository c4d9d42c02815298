"""CSV that spreadsheets open safely: formula cells escaped, optional UTF-8 BOM for Excel.

A cell a student controls (a self-typed id, a file or folder name) that starts
with ``=``, ``+``, ``-``, ``@`` (or a tab or carriage return, which some
spreadsheets skip before reading a formula) would be run as a formula by
Excel, LibreOffice or Google Sheets (CSV injection). Such cells get a leading
``'``, which spreadsheets show as text. Plain numbers (``-0.5``) are left alone:
they are data, not formulas.
"""
from __future__ import annotations

import csv
import io
import re
from typing import Iterable

__all__ = ["safe_cell", "csv_text", "BOM"]

FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
BOM = "\ufeff"
_NUMBER = re.compile(r"^[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?$")


def safe_cell(value) -> str:
    """``value`` as text a spreadsheet shows as text (see the module docstring)."""
    text = "" if value is None else str(value)
    if text.startswith(FORMULA_START) and not _NUMBER.match(text):
        return "'" + text
    return text


def csv_text(rows: Iterable[Iterable], bom: bool = False) -> str:
    """Rows as CSV text (LF line ends), every cell through :func:`safe_cell`.

    ``bom=True`` prefixes a UTF-8 byte-order mark, which Excel on Windows
    needs to read non-ASCII names correctly.
    """
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    for row in rows:
        writer.writerow([safe_cell(cell) for cell in row])
    return (BOM if bom else "") + out.getvalue()
