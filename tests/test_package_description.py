"""The package index page: pyproject's readme reads on its own, without the repository."""

from __future__ import annotations

import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).parents[1]
# tomllib is 3.11+, and the project supports 3.10
README_FILE = re.search(r'^readme = "([^"]+)"', (ROOT / "pyproject.toml").read_text(), flags=re.M).group(1)
TEXT = (ROOT / README_FILE).read_text()
BLOCKS = re.findall(r"```python\n(.*?)```", TEXT, flags=re.S)


def test_description_is_not_the_repository_readme():
    # the README's relative image links and make targets mean nothing on an index page
    assert README_FILE != "README.md"


def test_description_links_are_absolute():
    targets = re.findall(r"\]\(([^)]*)\)", TEXT) + re.findall(r"""src=["']([^"']*)""", TEXT)
    relative = [t for t in targets if not re.match(r"https?://", t)]
    assert relative == []


def test_description_needs_no_checkout_tools():
    commands = [line for line in TEXT.splitlines() if re.match(r"\s*make\b", line)]
    assert commands == []
    assert "pip install cmarl" in TEXT


def test_source_distribution_carries_the_docs_it_names():
    manifest = (ROOT / "MANIFEST.in").read_text()
    assert "recursive-include docs *.md" in manifest and README_FILE in manifest


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_description_example_runs(index):
    exec(compile(BLOCKS[index], f"{README_FILE}[python block {index}]", "exec"), {})
