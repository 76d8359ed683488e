"""Download the zoo agents from openai/multiagent-competition and verify their SHA-256.

Usage::

    python -m torchrl_ere.victims.download --dest DIR [--only sumo/ants] [--base-url URL]

Then ``export TORCHRL_ERE_ZOO=DIR``. Files already present with the right checksum are skipped; a
download is written to a temporary file and renamed only once its checksum matches.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import urllib.request
from collections.abc import Callable
from pathlib import Path

from torchrl_ere.cli import check_writable, user_errors
from torchrl_ere.victims.zoo import ZOO_SHA256, ZooFileError, sha256_file

BASE_URL = "https://raw.githubusercontent.com/openai/multiagent-competition/master/agent-zoo"


def download_file(url: str, dest: Path, sha256: str, *, opener: Callable = urllib.request.urlopen) -> Path:
    """Fetch ``url`` to ``dest`` atomically; ZooFileError (and nothing written) on a checksum mismatch."""
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = dest.with_name(dest.name + ".part")
    digest = hashlib.sha256()
    try:
        with opener(url) as response, open(tmp, "wb") as f:
            for block in iter(lambda: response.read(1 << 20), b""):
                digest.update(block)
                f.write(block)
        if digest.hexdigest() != sha256:
            raise ZooFileError(f"{url}: SHA-256 {digest.hexdigest()} does not match the published {sha256}")
        os.replace(tmp, dest)
    finally:
        tmp.unlink(missing_ok=True)
    return dest


def download_zoo(dest: str | os.PathLike, *, only: str = "", base_url: str = BASE_URL,
                 opener: Callable = urllib.request.urlopen, log=print) -> list[Path]:
    """Fetch every published file (or those whose path starts with ``only``) into ``dest``."""
    dest, log = Path(dest), log or (lambda message: None)
    names = [n for n in sorted(ZOO_SHA256) if n.startswith(only)]
    if not names:
        raise ValueError(f"--only {only!r} matches no zoo file; files: {sorted(ZOO_SHA256)}")
    done = []
    for name in names:
        path = dest / name
        if path.is_file() and sha256_file(path) == ZOO_SHA256[name]:
            log(f"ok (present)  {name}")
        else:
            download_file(f"{base_url.rstrip('/')}/{name}", path, ZOO_SHA256[name], opener=opener)
            log(f"downloaded    {name}")
        done.append(path)
    return done


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dest", required=True, help="directory to hold the zoo (then set TORCHRL_ERE_ZOO to it)")
    parser.add_argument("--only", default="", help="only files whose path starts with this, e.g. sumo/ants")
    parser.add_argument("--base-url", default=BASE_URL, help="where agent-zoo/ is served")
    args = parser.parse_args(argv)
    try:
        with user_errors("torchrl_ere.victims.download", (OSError,)):  # OSError: also an unreachable server
            check_writable(args.dest, "zoo folder")
            download_zoo(args.dest, only=args.only, base_url=args.base_url)
    except SystemExit as exit_:
        return int(exit_.code)
    print(f"export TORCHRL_ERE_ZOO={Path(args.dest).resolve()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
