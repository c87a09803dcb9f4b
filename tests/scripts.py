"""``run_train``: one of the repository's ``train/`` scripts in a fresh interpreter, or in several under torchrun (the
end-to-end script tests)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def run_train(script: str, *flags: str, processes: int = 1, timeout: float = 300) -> subprocess.CompletedProcess:
    """Run ``train/<script>`` with ``flags`` from the repository root, under torchrun with gloo when ``processes`` > 1
    (one thread each); it must succeed within ``timeout`` seconds."""
    launcher = [] if processes == 1 else ["-m", "torch.distributed.run", "--standalone", "--nproc-per-node",
                                          str(processes)]
    env = {**os.environ, "PYTHONPATH": str(REPO)} | ({} if processes == 1 else {"OMP_NUM_THREADS": "1"})
    result = subprocess.run([sys.executable, *launcher, str(REPO / "train" / script), *flags], capture_output=True,
                            text=True, check=False, cwd=REPO, env=env, timeout=timeout)
    assert result.returncode == 0, result.stderr[-4000:]
    return result
