"""Download the zoo agents from openai/multiagent-competition and verify their SHA-256.

The library the ``torchrl_ere-download-zoo`` command (:mod:`torchrl_ere.download_zoo`) runs: files
already present with the right checksum are skipped; a download is written to a temporary file and
renamed only once its checksum matches. A failed download leaves no empty folders behind; without
internet access, copy the ``agent-zoo/`` tree of openai/multiagent-competition by hand into a folder
and set ``TORCHRL_ERE_ZOO`` to it.
"""

from __future__ import annotations

import hashlib
import os
import urllib.error
import urllib.parse
import urllib.request
from collections.abc import Callable
from pathlib import Path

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


class ZooUnreachableError(OSError):
    """The zoo's host could not be reached (no network, a name that does not resolve, a refused connection)."""


def unreachable_message(base_url: str, reason: object) -> str:
    host = urllib.parse.urlsplit(base_url).netloc or base_url
    return (f"could not reach {host} to download the zoo ({reason}). Without internet "
            f"access, copy the {len(ZOO_SHA256)} zoo files by hand into a folder, laid out as agent-zoo/ in "
            "github.com/openai/multiagent-competition (<folder>/sumo/ants/agent_parameters-v1.pkl, ...), and "
            "point TORCHRL_ERE_ZOO to it (export TORCHRL_ERE_ZOO=<folder>); or give a mirror with --base-url")


def _missing_folders(dest: Path, names: list[str]) -> list[Path]:
    """The folders a download of ``names`` into ``dest`` would create (``dest`` included), deepest first."""
    folders = {dest, *(parent for name in names for parent in (dest / name).parents
                       if parent == dest or dest in parent.parents)}
    return sorted((f for f in folders if not f.exists()), key=lambda f: len(f.parts), reverse=True)


def download_zoo(dest: str | os.PathLike, *, only: str = "", base_url: str = BASE_URL,
                 opener: Callable = urllib.request.urlopen, log=print) -> list[Path]:
    """Fetch every published file (or those whose path starts with ``only``) into ``dest``.

    An unreachable host raises :class:`ZooUnreachableError` saying how to install the zoo by hand; on any
    failure the folders this call created and left empty are removed.
    """
    dest, log = Path(dest), log or (lambda message: None)
    names = [n for n in sorted(ZOO_SHA256) if n.startswith(only)]
    if not names:
        raise ValueError(f"--only {only!r} matches no zoo file; files: {sorted(ZOO_SHA256)}")
    created = _missing_folders(dest, names)
    done = []
    try:
        for name in names:
            path = dest / name
            if path.is_file() and sha256_file(path) == ZOO_SHA256[name]:
                log(f"ok (present)  {name}")
            else:
                url = f"{base_url.rstrip('/')}/{name}"
                try:
                    download_file(url, path, ZOO_SHA256[name], opener=opener)
                except urllib.error.HTTPError as err:  # the host answered: a missing or refused file
                    raise OSError(f"could not download {url}: HTTP {err.code} {err.reason}") from None
                except urllib.error.URLError as err:  # no answer at all
                    raise ZooUnreachableError(unreachable_message(base_url, err.reason)) from None
                log(f"downloaded    {name}")
            done.append(path)
    except BaseException:
        for folder in created:  # deepest first: a folder empties once its sub-folders are gone
            if folder.is_dir() and not any(folder.iterdir()):
                folder.rmdir()
        raise
    return done

