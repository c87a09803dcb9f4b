"""Helpers shared by the training scripts."""

import pytest
import torch

from unitracker.learn.runs import start_process


@pytest.mark.parametrize("tf32", [True, False])
def test_start_process_sets_the_matmul_precision_and_runs_alone(tf32, monkeypatch):
    for name in ("WORLD_SIZE", "RANK", "LOCAL_RANK"):
        monkeypatch.delenv(name, raising=False)
    saved = torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32
    try:
        context = start_process("cpu", tf32=tf32)
        assert torch.backends.cuda.matmul.allow_tf32 is tf32 and torch.backends.cudnn.allow_tf32 is tf32
        assert context.world_size == 1 and context.device.type == "cpu"
    finally:
        torch.backends.cuda.matmul.allow_tf32, torch.backends.cudnn.allow_tf32 = saved
