"""The benchmark scripts: ``python benchmarks/bench_<name>.py`` (``--help``) runs one, as does
``python -m benchmarks.bench_<name>`` from the repository root.

A package so that scripts and tests import each other by name (``from benchmarks.bench_batched import
own_states_rate``). Each script puts its own checkout first on ``sys.path``, so it measures, and records the
commit of, the ``torchrl_ere`` beside it, installed or not. Every result it writes carries the provenance
of the run (:func:`started`, :mod:`torchrl_ere.provenance`): commit, command line, machine, package versions.
"""

from __future__ import annotations

import sys
from typing import Any

from torchrl_ere.provenance import provenance


def started(script: str, argv: list[str] | None = None) -> dict[str, Any]:
    """The provenance of a benchmark starting now: ``script`` (its ``__file__``) run with ``argv`` (default:
    this process's arguments; a test calling ``main(argv)`` records the arguments it passed)."""
    return provenance([script, *(sys.argv[1:] if argv is None else argv)])
