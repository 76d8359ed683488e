"""The version is written once per release: pyproject.toml and ``torchrl_ere.__version__`` agree, and the
CHANGELOG keeps an Unreleased section above dated releases, each heading once per section."""

import re
import tomllib
from pathlib import Path

import torchrl_ere

REPO = Path(__file__).resolve().parents[1]


def test_pyproject_and_package_versions_agree():
    assert tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"] == torchrl_ere.__version__


def test_changelog_sections():
    text = (REPO / "CHANGELOG.md").read_text()
    sections = re.split(r"^## ", text, flags=re.M)[1:]
    titles = [s.splitlines()[0] for s in sections]
    assert titles[0] == "[Unreleased]"
    releases = [re.fullmatch(r"\[(\d+\.\d+\.\d+)\] - \d{4}-\d{2}-\d{2}", t) for t in titles[1:]]
    assert releases and all(releases), titles
    released = [tuple(map(int, m.group(1).split("."))) for m in releases]
    assert released == sorted(released, reverse=True), "releases newest first"
    assert tuple(int(x) for x in re.match(r"(\d+)\.(\d+)\.(\d+)", torchrl_ere.__version__).groups()) > released[0]
    for section in sections:
        headings = re.findall(r"^### (\w+)$", section, flags=re.M)
        assert len(headings) == len(set(headings)), f"{section.splitlines()[0]}: a heading twice: {headings}"
        assert set(headings) <= {"Added", "Changed", "Deprecated", "Removed", "Fixed", "Security"}, headings
