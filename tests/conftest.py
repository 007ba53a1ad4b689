"""Puts the test helper modules (``envtools``, ``stub_task``) on the import path."""

import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).parent / "cmarl_envs"))
