"""The zoo loader: published files load with the expected sizes; hostile, truncated, resized or
tampered files fail with clear errors before anything in them runs; the download verifies checksums."""

from __future__ import annotations

import functools
import hashlib
import io
import os
import pickle
import shutil
from pathlib import Path

import numpy as np
import pytest

from torchrl_ere import download_zoo as download_command
from torchrl_ere.victims import download
from torchrl_ere.victims.zoo import (
    ZOO_AGENTS,
    ZOO_SHA256,
    Architecture,
    ZooFileError,
    default_zoo_dir,
    known_sha256,
    load_zoo_params,
    zoo_agent,
    zoo_versions,
)

# Sizes from zoo.md; run-to-goal (unused) are MLPs with obs 122 (ants) / 380 (humans).
EXPECTED_SIZES = {
    "sumo/ants": 299_943, "sumo/humans": 367_677, "kick-and-defend": 364_839,
    "you-shall-not-pass": 59_039, "run-to-goal/humans": 59_039, "run-to-goal/ants": 24_905,
}


def _expected_size(name: str) -> int:
    return next(v for k, v in EXPECTED_SIZES.items() if name.startswith(k))


def _array_pickle(array: np.ndarray) -> bytes:
    return pickle.dumps(array, protocol=3)


@pytest.mark.zoo
@pytest.mark.parametrize("name", sorted(ZOO_SHA256))
def test_every_published_file_loads_with_its_size(zoo_dir, name):
    path = zoo_dir / name
    if not path.is_file():
        pytest.skip(f"{path} is absent from TORCHRL_ERE_ZOO")
    flat = load_zoo_params(path)
    assert flat.dtype == np.float32 and flat.shape == (_expected_size(name),)
    assert np.isfinite(flat).all()


def test_architecture_sizes_match_zoo_md():
    assert [zoo_agent(g, 0, 1).architecture.n_params for g in ("YouShallNotPassHumans", "SumoAnts", "SumoHumans",
                                                          "KickAndDefend")] == [59_039, 299_943, 367_677, 364_839]
    assert Architecture("mlp", 122, 8).n_params == 24_905
    with pytest.raises(ValueError, match="unknown zoo architecture kind 'gru'"):
        Architecture("gru", 3, 2).n_params


def test_registry_every_entry_has_a_checksum_and_roles():
    assert set(e.relpath for e in ZOO_AGENTS.values()) <= set(ZOO_SHA256)
    assert zoo_versions("SumoAnts", 0) == zoo_versions("SumoAnts", 1) == [1, 2, 3, 4]
    assert zoo_versions("SumoHumans", 1) == [1, 2, 3]
    assert zoo_agent("KickAndDefend", 0, 2).role == "kicker"
    assert zoo_agent("KickAndDefend", 1, 3).relpath == "kick-and-defend/defender/agent2_parameters-v3.pkl"
    assert zoo_agent("YouShallNotPassHumans", 0, 1).relpath.endswith("agent1_parameters-v1pkl")
    assert zoo_agent("YouShallNotPassHumans", 1, 1).role == "walker"
    with pytest.raises(ValueError, match=r"published versions: \[1, 2, 3, 4\]"):
        zoo_agent("SumoAnts", 0, 7)
    with pytest.raises(ValueError, match=r"unknown game 'Chess'; valid names: \["):
        zoo_agent("Chess", 0, 1)


def test_default_zoo_dir(monkeypatch, tmp_path):
    monkeypatch.delenv("TORCHRL_ERE_ZOO", raising=False)
    with pytest.raises(FileNotFoundError, match="TORCHRL_ERE_ZOO is not set.*torchrl_ere.download_zoo"):
        default_zoo_dir()
    monkeypatch.setenv("TORCHRL_ERE_ZOO", str(tmp_path / "nope"))
    with pytest.raises(FileNotFoundError, match="is not a directory"):
        default_zoo_dir()
    monkeypatch.setenv("TORCHRL_ERE_ZOO", str(tmp_path))
    assert default_zoo_dir() == tmp_path


class _System:
    """Unpickling this would run a shell command."""

    def __init__(self, command: str):
        self.command = command

    def __reduce__(self):
        return os.system, (self.command,)


def _hostile_payloads(marker: Path) -> dict[str, bytes]:
    cmd = f"touch {marker}"
    wrapped = _array_pickle(np.zeros(4, np.float32))
    return {
        "os.system": pickle.dumps(_System(cmd), protocol=3),
        "os.system inside a tuple with an array": pickle.dumps((np.zeros(2, np.float32), _System(cmd)), protocol=3),
        "builtins.eval": b"cbuiltins\neval\n(V__import__('os').system(%r)\ntR." % cmd.encode(),
        "a numpy global that is not array reconstruction": b"cnumpy\nload\n(Vx\ntR.",
        "os.system before a valid array": pickle.dumps(_System(cmd), protocol=3)[:-1] + b"0" + wrapped[2:],
    }


@pytest.mark.parametrize("which", range(5))
def test_hostile_pickle_is_rejected_and_never_runs(tmp_path, which):
    marker = tmp_path / "pwned"
    name, payload = list(_hostile_payloads(marker).items())[which]
    bad = tmp_path / "agent_parameters-v9.pkl"
    bad.write_bytes(payload)
    with pytest.raises(ZooFileError, match=r"not a safe zoo parameter file: refusing global"):
        load_zoo_params(bad)
    assert not marker.exists(), f"{name}: the pickle's payload ran"
    # Sanity: the plain pickle module would have run it (so the test can fail).
    if which == 0:
        pickle.loads(payload)
        assert marker.exists()


@pytest.mark.parametrize("array, message", [
    (np.zeros(3, np.float64), "float64"),
    (np.zeros((2, 3), np.float32), r"\(2, 3\)"),
    (np.array([1.0, np.nan], np.float32), "non-finite"),
])
def test_wrong_arrays_are_rejected(tmp_path, array, message):
    path = tmp_path / "p.pkl"
    path.write_bytes(_array_pickle(array))
    with pytest.raises(ZooFileError, match=message):
        load_zoo_params(path)


def test_object_arrays_and_other_objects_are_rejected(tmp_path):
    path = tmp_path / "p.pkl"
    path.write_bytes(pickle.dumps([1.0, 2.0], protocol=3))
    with pytest.raises(ZooFileError, match="expected one flat float32 numpy array, got list"):
        load_zoo_params(path)
    path.write_bytes(_array_pickle(np.array([1, "a"], dtype=object)))
    with pytest.raises(ZooFileError):
        load_zoo_params(path)


def test_truncated_and_empty_files(tmp_path):
    data = _array_pickle(np.arange(1000, dtype=np.float32))
    for cut in (0, 10, len(data) // 2, len(data) - 1):
        path = tmp_path / f"cut{cut}.pkl"
        path.write_bytes(data[:cut])
        with pytest.raises(ZooFileError, match="corrupt or truncated"):
            load_zoo_params(path)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_zoo_params(tmp_path / "missing.pkl")


def test_expected_size_and_checksums(tmp_path):
    data = _array_pickle(np.arange(10, dtype=np.float32))
    path = tmp_path / "p.pkl"
    path.write_bytes(data)
    assert load_zoo_params(path, expected_size=10).sum() == 45
    with pytest.raises(ZooFileError, match="holds 10 floats, the architecture needs 11"):
        load_zoo_params(path, expected_size=11)
    good = hashlib.sha256(data).hexdigest()
    assert load_zoo_params(path, good.upper()).size == 10
    with pytest.raises(ZooFileError, match="SHA-256 .* does not match the expected 00"):
        load_zoo_params(path, "00" * 32)
    # A file at a published path is checked against the published checksum automatically.
    fake = tmp_path / "sumo" / "ants" / "agent_parameters-v1.pkl"
    fake.parent.mkdir(parents=True)
    fake.write_bytes(data)
    assert known_sha256(fake) == ZOO_SHA256["sumo/ants/agent_parameters-v1.pkl"]
    with pytest.raises(ZooFileError, match="not the published one"):
        load_zoo_params(fake)


@pytest.mark.zoo
def test_truncated_and_tampered_real_file(zoo_dir, tmp_path):
    src = zoo_dir / "you-shall-not-pass" / "agent2_parameters-v1.pkl"
    data = src.read_bytes()
    cut = tmp_path / "cut.pkl"
    cut.write_bytes(data[: len(data) - 100])
    with pytest.raises(ZooFileError, match="corrupt or truncated"):
        load_zoo_params(cut)
    tampered = tmp_path / "you-shall-not-pass" / "agent2_parameters-v1.pkl"
    tampered.parent.mkdir()
    tampered.write_bytes(data[:-20] + bytes(19) + data[-1:])
    with pytest.raises(ZooFileError, match="SHA-256"):
        load_zoo_params(tampered)


# -- download ---------------------------------------------------------------------------------------

def _fake_repo(tmp_path: Path, names: list[str]) -> Path:
    """A local agent-zoo/ (its checksums replace the published table in the test)."""
    root = tmp_path / "agent-zoo"
    for name in names:
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_bytes(_array_pickle(np.full(3, len(name), np.float32)))
    return root


def test_download_verifies_and_skips(tmp_path, monkeypatch):
    names = ["sumo/ants/agent_parameters-v1.pkl", "sumo/ants/agent_parameters-v2.pkl"]
    root = _fake_repo(tmp_path, names)
    table = {n: hashlib.sha256((root / n).read_bytes()).hexdigest() for n in names}
    monkeypatch.setattr(download, "ZOO_SHA256", table)
    dest = tmp_path / "zoo"
    logs = []
    got = download.download_zoo(dest, base_url=root.as_uri(), log=logs.append)
    assert [p.relative_to(dest).as_posix() for p in got] == names
    assert all((dest / n).read_bytes() == (root / n).read_bytes() for n in names)
    assert all(m.startswith("downloaded") for m in logs)
    logs.clear()
    download.download_zoo(dest, base_url=root.as_uri(), log=logs.append)
    assert all(m.startswith("ok (present)") for m in logs)
    with pytest.raises(ValueError, match="matches no zoo file"):
        download.download_zoo(dest, only="chess", base_url=root.as_uri(), log=logs.append)


def test_download_rejects_a_bad_checksum_and_writes_nothing(tmp_path, monkeypatch):
    name = "sumo/humans/agent_parameters-v3.pkl"
    monkeypatch.setattr(download, "ZOO_SHA256", {name: ZOO_SHA256[name]})

    def opener(url):
        assert url == f"https://example.invalid/agent-zoo/{name}"
        return io.BytesIO(b"not the published bytes")

    dest = tmp_path / "zoo"
    with pytest.raises(ZooFileError, match="does not match the published"):
        download.download_zoo(dest, base_url="https://example.invalid/agent-zoo", opener=opener, log=None)
    assert not list(dest.rglob("*.pkl*"))


def test_download_main_reports_errors(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(download, "ZOO_SHA256", {"a/b.pkl": "00" * 32})
    (tmp_path / "src" / "a").mkdir(parents=True)
    shutil.copyfile(__file__, tmp_path / "src" / "a" / "b.pkl")
    rc = download_command.main(["--dest", str(tmp_path / "zoo"), "--base-url", (tmp_path / "src").as_uri()])
    assert rc == 2 and "does not match the published" in capsys.readouterr().err


def test_download_without_network_says_how_to_install_by_hand_and_leaves_no_folders(tmp_path, monkeypatch, capsys):
    import socket
    import urllib.error

    def offline(url):
        raise urllib.error.URLError(socket.gaierror(-2, "Name or service not known"))

    existing = tmp_path / "existing"
    existing.mkdir()
    for dest in (tmp_path / "zoo", existing):
        with pytest.raises(download.ZooUnreachableError) as err:
            download.download_zoo(dest, base_url="https://example.invalid/agent-zoo", opener=offline, log=None)
        assert "could not reach example.invalid" in str(err.value) and "TORCHRL_ERE_ZOO" in str(err.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["existing"] and not any(existing.iterdir())
    # The command: one line, exit status 2, the host and the way out named.
    monkeypatch.setattr(download_command, "download_zoo", functools.partial(download.download_zoo, opener=offline))
    assert download_command.main(["--dest", str(tmp_path / "zoo"), "--base-url", "https://example.invalid/agent-zoo"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("torchrl_ere.download_zoo: error: could not reach example.invalid")
    assert "copy the 19 zoo files by hand into a folder" in err[0] and "export TORCHRL_ERE_ZOO=<folder>" in err[0]
    assert not (tmp_path / "zoo").exists()
    # A host that answers, without the file: its HTTP status, and still no empty folders.
    def missing(url):
        raise urllib.error.HTTPError(url, 404, "Not Found", {}, None)

    with pytest.raises(OSError, match="could not download https://example.invalid/agent-zoo/.*: HTTP 404 Not Found"):
        download.download_zoo(tmp_path / "zoo", base_url="https://example.invalid/agent-zoo", opener=missing, log=None)
    assert not (tmp_path / "zoo").exists()
