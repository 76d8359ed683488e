"""Summarise a sweep: ``python -m torchrl_ere.report <multirun dir> [--out DIR]``.

Writes ``report.md`` (the paper's tables: rows = games, columns = methods or settings, cells = mean
+- std over seeds of the best and of the final win / non-loss rate with the seeds and frames; then one
row per configuration), ``report.csv`` and ``report_cells.csv`` (the same numbers) and
``win_rate.png`` / ``non_loss_rate.png`` (a panel per game, mean +- std over seeds, as its Figures 2
and 11; needs matplotlib, the ``report`` extra), and prints the tables.
"""

from __future__ import annotations

import argparse

from torchrl_ere.cli import check_writable, user_errors
from torchrl_ere.training.reporting import PLOTS_HINT, find_runs, report_markdown, write_report


def main(argv: list[str] | None = None) -> int:
    """Command-line entry (also the ``torchrl_ere-report`` script); returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m torchrl_ere.report", description=__doc__.splitlines()[0])
    parser.add_argument("runs", help="a Hydra multirun directory (or any folder of runs)")
    parser.add_argument("--out", default=None, help="output folder (default: the runs folder)")
    args = parser.parse_args(argv)
    with user_errors("torchrl_ere.report"):
        find_runs(args.runs)  # no folder, or no runs in it
        check_writable(args.out or args.runs, "output folder")
        paths = write_report(args.runs, args.out)
    print(report_markdown(find_runs(args.runs)))
    for name, path in paths.items():
        print(f"{name}: {path}")
    if "win_plot" not in paths:
        print(PLOTS_HINT)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
