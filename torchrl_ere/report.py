"""Summarise a sweep: ``python -m torchrl_ere.report <multirun dir> [<more dirs>] [--out DIR]``.

Writes ``report.md`` (the paper's tables: rows = games, columns = methods or settings, cells = mean
+- std over seeds of the best and of the final win / non-loss rate with the seeds and frames; then one
row per configuration), ``report.csv`` and ``report_cells.csv`` (the same numbers) and
``win_rate.png`` / ``non_loss_rate.png`` (a panel per game, mean +- std over seeds, as its Figures 2
and 11), and prints the tables; ``provenance.json`` records the command, commit, machine and packages that
wrote them. Several folders (e.g. one sweep per game) make one report, with ``--out``.
The ``report`` extra has what it needs: pandas for the tables, matplotlib for the plots (skipped without).
A folder of victim-retraining runs (``python -m torchrl_ere.retrain``) and ``evaluate masking=true``
results gets the defense report instead: ``table7.md`` / ``table7.csv``, ``figure3.png`` and
``table1.md`` (:mod:`torchrl_ere.defense.aggregation`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from torchrl_ere.cli import check_writable, plain_text, user_errors
from torchrl_ere.provenance import provenance, write_json
from torchrl_ere.defense.aggregation import has_defense_results, write_defense_report
from torchrl_ere.training.aggregation import PLOTS_HINT, find_runs, report_markdown, require_pandas, write_report


def main(argv: list[str] | None = None) -> int:
    """Command-line entry (also the ``torchrl_ere-report`` script); returns the exit status."""
    parser = argparse.ArgumentParser(prog="python -m torchrl_ere.report", description=plain_text(__doc__.splitlines()[0]))
    parser.add_argument("runs", nargs="+", help="Hydra multirun directories (or any folders of runs)")
    parser.add_argument("--out", default=None, help="output folder (default: the runs folder, when there is one)")
    args = parser.parse_args(argv)
    if len(args.runs) > 1 and args.out is None:
        parser.error(f"{len(args.runs)} run folders make one report: name its folder with --out")
    with user_errors("torchrl_ere.report", extra=(ImportError,)):
        require_pandas()  # the report extra: say how to get it before reading any run
    with user_errors("torchrl_ere.report"):
        if len(args.runs) == 1 and defense_report(args.runs[0], args.out):
            return 0
        runs = find_runs(args.runs)  # no folder, or no runs in it
        check_writable(args.out or args.runs[0], "output folder")
        paths = write_report(args.runs, args.out, runs)
        out = Path(args.out or args.runs[0])
        paths["provenance"] = write_json(out / "provenance.json", provenance(["python", "-m", "torchrl_ere.report",
                                                                             *(argv if argv is not None else sys.argv[1:])]))
    print(report_markdown(runs))
    for name, path in paths.items():
        print(f"{name}: {path}")
    if "win_plot" not in paths:
        print(PLOTS_HINT)
    return 0


def defense_report(runs: str, out: str | None) -> bool:
    """Tables 1 and 7 and Figure 3 when ``runs`` holds defense results; False when it holds none."""
    if not Path(runs).is_dir() or not has_defense_results(runs):
        return False
    check_writable(out or runs, "output folder")
    for name, path in write_defense_report(runs, out).items():
        if path.suffix == ".md":
            print(path.read_text())
        print(f"{name}: {path}")
    return True


if __name__ == "__main__":
    raise SystemExit(main())
