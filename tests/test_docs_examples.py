"""The docs site's consumer pages, context page and "Adding an algorithm" run as written: every ```python block, alone.

A page's blocks skip, with the reason, where the consumer it documents is not installed
(``REQUIRES``): RLlib is left out of the dev environment (``ray[rllib]`` pins an older
gymnasium), TorchRL and SuperSuit + SB3 come with the ``interop`` and ``dev`` extras.
"""

from __future__ import annotations

import importlib
import multiprocessing
import pathlib
import re
import warnings

import pytest

DOCS = pathlib.Path(__file__).parents[1] / "docs"
PAGES = [DOCS / "contexts.md", DOCS / "baselines" / "adding.md", *sorted((DOCS / "consumers").glob("*.md"))]
REQUIRES = {  # page -> modules its blocks import
    "rllib.md": ("ray.rllib",),
    "torchrl.md": ("torchrl",),
    "benchmarl.md": ("torchrl", "hydra", "cmarl_envs.benchmarl"),  # it readies benchmarl for torchrl 0.15
    "sb3_supersuit.md": ("supersuit", "stable_baselines3"),
}
BLOCKS = [
    pytest.param(page, index, code, id=f"{page.relative_to(DOCS)}[{index}]")
    for page in PAGES
    for index, code in enumerate(re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S))
]


def _require(page: pathlib.Path) -> None:
    for module in REQUIRES.get(page.name, ()):
        try:
            importlib.import_module(module)
        except ImportError as e:
            pytest.skip(f"{page.name} documents {module}, which does not import here ({e})")


@pytest.mark.parametrize(("page", "index", "code"), BLOCKS)
def test_docs_example_runs(page, index, code):
    _require(page)
    start_method = multiprocessing.get_start_method(allow_none=True)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the consumers' own deprecation and checker warnings
            exec(compile(code, f"{page.relative_to(DOCS)}[python block {index}]", "exec"), {})
    finally:  # importing torchrl switches the process to "spawn"; the rest of the suite expects the default
        multiprocessing.set_start_method(start_method, force=True)


def test_every_consumer_page_has_examples():
    names = {page.name for page in PAGES}
    assert {"torchrl.md", "sb3_supersuit.md", "pettingzoo_gymnasium.md", "rllib.md", "contexts.md"} <= names
    for page in PAGES:
        assert "```python\n" in page.read_text(), page.name
