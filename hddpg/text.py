"""Small helpers for the words people read: counts with their nouns."""

from __future__ import annotations


def plural(n: int, noun: str, nouns: str | None = None) -> str:
    """``1 simulator``, ``2 simulators``, ``0 simulators`` (``nouns`` for an irregular
    plural)."""
    return f"{n} {noun if n == 1 else (nouns or noun + 's')}"
