"""tests/py/README.md names every test file here, so its table cannot drift from the suite."""
from __future__ import annotations

from harness import REPO_ROOT

HERE = REPO_ROOT / "tests" / "py"


def test_readme_lists_every_test_file():
    text = (HERE / "README.md").read_text()
    missing = sorted(p.name for p in HERE.glob("test_*.py") if f"`{p.name}`" not in text)
    assert not missing, f"tests/py/README.md does not describe: {', '.join(missing)}"
