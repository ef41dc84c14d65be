"""`ruff check` passes with the rules in pyproject.toml ([tool.ruff.lint]): the test command is
also the lint command, so an unused import or an undefined name fails the suite."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def ruff(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ruff", *args], cwd=cwd, capture_output=True, text=True)


def test_ruff_is_installed_with_the_test_extra():
    assert ruff("--version").returncode == 0, "ruff is missing: pip install -e '.[test]'"


def test_the_code_base_passes_ruff():
    out = ruff("check", "--no-cache", ".")
    assert out.returncode == 0, out.stdout + out.stderr


def test_ruff_sees_an_unused_import_with_these_rules(tmp_path):
    (tmp_path / "pyproject.toml").write_text((ROOT / "pyproject.toml").read_text())
    (tmp_path / "bad.py").write_text("import os\n")
    out = ruff("check", "--no-cache", "bad.py", cwd=tmp_path)
    assert out.returncode == 1 and "F401" in out.stdout, out.stdout + out.stderr
