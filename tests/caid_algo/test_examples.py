"""The examples run as documented, at tiny budgets (smoke only, as CleanRL's script tests)."""

import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).parents[2]


def test_train_caid_example(tmp_path):
    out = tmp_path / "model.zip"
    cmd = [sys.executable, str(ROOT / "examples/train_caid.py"), "--steps", "400", "--eval-every", "200",
           "--batch-size", "2", "--save", str(out)]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=True)
    lines = proc.stdout.strip().splitlines()
    assert lines[0].split()[:2] == ["steps", "episodes"]
    assert [int(line.split()[0]) for line in lines[1:3]] == [200, 400]
    assert out.exists()
