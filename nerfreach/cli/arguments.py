"""Argument types and output helpers shared by the ``nerfreach`` subcommands."""

from __future__ import annotations

import argparse
import inspect
import sys

__all__ = ["default_of", "non_negative_float", "positive_int", "print_summary", "strict_status"]


def default_of(function, name: str):
    """The default of ``function``'s parameter ``name``, so that an option's default is the
    function's own and is stated once (only for functions of light modules: the parser is
    built on every invocation)."""
    return inspect.signature(function).parameters[name].default


def positive_int(text: str) -> int:
    """An argparse type: an integer > 0."""
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text}")
    return value


def non_negative_float(text: str) -> float:
    """An argparse type: a number >= 0."""
    value = float(text)
    if not value >= 0.0:
        raise argparse.ArgumentTypeError(f"expected a non-negative number, got {text}")
    return value


def strict_status(args: argparse.Namespace, summary: dict) -> int:
    """Exit status 1 under ``--strict`` when the run flagged itself as failed."""
    if args.strict and summary.get("failed"):
        reasons = summary.get("flags") or [summary.get("warning", "failed")]
        print(f"nerfreach {args.command}: failed (--strict): {reasons[0]}", file=sys.stderr)
        return 1
    return 0


def print_summary(summary: object) -> None:
    """Prints a result dict one ``key: value`` line at a time (floats to 4 digits)."""
    if isinstance(summary, dict):
        for key, value in summary.items():
            if isinstance(value, float):
                value = f"{value:.4g}"
            print(f"{key}: {value}")
