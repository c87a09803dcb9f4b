"""``run_train``: one of the repository's ``train/`` scripts in a fresh interpreter (the end-to-end script tests)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run_train(script: str, *flags: str, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``train/<script>`` with ``flags`` from the repository root; it must succeed within ``timeout`` seconds."""
    result = subprocess.run([sys.executable, str(REPO / "train" / script), *flags], capture_output=True, text=True,
                            check=False, cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}, timeout=timeout)
    assert result.returncode == 0, result.stderr[-4000:]
    return result
