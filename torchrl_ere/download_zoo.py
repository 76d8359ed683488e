"""Download the zoo agents from openai/multiagent-competition and verify their SHA-256.

Usage::

    python -m torchrl_ere.download_zoo --dest DIR [--only sumo/ants] [--base-url URL]

(also the ``torchrl_ere-download-zoo`` script). Then ``export TORCHRL_ERE_ZOO=DIR``. Files already present
with the right checksum are skipped, and a failed download leaves nothing behind
(:mod:`torchrl_ere.victims.download`); without internet access, copy the ``agent-zoo/`` tree of
openai/multiagent-competition by hand into a folder and set ``TORCHRL_ERE_ZOO`` to it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from torchrl_ere.cli import check_writable, plain_text, user_errors
from torchrl_ere.victims.download import BASE_URL, download_zoo

PROG = "torchrl_ere.download_zoo"


def main(argv: list[str] | None = None) -> int:
    """Command-line entry (also the ``torchrl_ere-download-zoo`` script); returns the exit status."""
    parser = argparse.ArgumentParser(description=plain_text(__doc__.split("\n\n")[0]))
    parser.add_argument("--dest", required=True, help="directory to hold the zoo (then set TORCHRL_ERE_ZOO to it)")
    parser.add_argument("--only", default="", help="only files whose path starts with this, e.g. sumo/ants")
    parser.add_argument("--base-url", default=BASE_URL, help="where agent-zoo/ is served")
    args = parser.parse_args(argv)
    try:
        with user_errors(PROG, (OSError,)):  # OSError: also an unreachable server
            check_writable(args.dest, "zoo folder")
            download_zoo(args.dest, only=args.only, base_url=args.base_url)
    except SystemExit as exit_:
        return int(exit_.code)
    print(f"export TORCHRL_ERE_ZOO={Path(args.dest).resolve()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
