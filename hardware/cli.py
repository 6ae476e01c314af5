"""Command-line commands of the hardware layer."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register the hardware commands (none yet)."""
    del subparsers
