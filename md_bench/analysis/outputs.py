"""Atomic writes: a table or figure is either the old file or the complete new one, never half written."""

from __future__ import annotations

from md_bench.atomic import write_atomic

__all__ = ["write_atomic"]
