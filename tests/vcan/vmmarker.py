"""A micro-VM that started on this machine once must start again: a skip there is a regression
(a lost package, a broken kernel cache), not an excuse. The marker lives outside the repository,
so a fresh clone on the same machine (CI) sees it; MEHAS_ALLOW_VM_SKIP=1 lets a skip through."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

VM_MARKER = Path(os.environ.get("MEHAS_VM_MARKER") or
                 Path(os.environ.get("XDG_STATE_HOME") or Path.home() / ".local" / "state") / "mehas" / "vm-started")


def skip_or_fail(reason: str) -> None:
    """pytest.skip(reason) where the VM never started here, else pytest.fail naming the marker."""
    if VM_MARKER.exists() and os.environ.get("MEHAS_ALLOW_VM_SKIP") != "1":
        pytest.fail(f"the micro-VM started on this machine before ({VM_MARKER}: {VM_MARKER.read_text().strip()}), "
                    f"and now it cannot: {reason}. Fix the VM, or set MEHAS_ALLOW_VM_SKIP=1 to accept the skip.")
    pytest.skip(f"vcan micro-VM unavailable: {reason}")
