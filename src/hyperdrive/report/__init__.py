"""HTML report of a calibration run: figures (matplotlib Agg → PNG) embedded in one self-contained page."""

from __future__ import annotations

from hyperdrive.report.html import Figure, Section, Table, render_report, write_report

__all__ = ["Figure", "Section", "Table", "render_report", "write_report"]
