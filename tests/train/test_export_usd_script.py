"""train/export_usd.py: a policy's rollout of a named clip, with its reference ghost, as a USD file."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from unitracker.motion.dataset import DatasetConfig

ONE_SEED = DatasetConfig(seed_count=1, real=False)

SHIPPED_TEACHER = Path(__file__).resolve().parents[2] / "checkpoints" / "teacher.pt"


def test_script_writes_one_time_sample_per_tracked_frame(train_script, device, tmp_path, capsys):
    from pxr import Usd

    export_usd = train_script("export_usd")
    out = tmp_path / "rollout.usdc"
    export_usd.main(export_usd.Args(clips=("proc/weight_shift/000",), checkpoint=SHIPPED_TEACHER, out=out,
                                    dataset=ONE_SEED, device=device))
    printed = capsys.readouterr().out
    tracked = re.search(r"proc/weight_shift/000: (tracked|failed) after (\d+) of (\d+) frames", printed)
    written = re.search(r"wrote .*: (\d+) frames", printed)
    assert tracked and written, printed
    assert tracked[1] == "tracked", "the shipped teacher tracks this clip to its end"
    assert int(written[1]) == int(tracked[2]) == int(tracked[3])
    stage = Usd.Stage.Open(str(out))
    assert stage.GetEndTimeCode() - stage.GetStartTimeCode() + 1 == int(written[1])


def test_unknown_clip_names_the_dataset_listing(train_script, tmp_path):
    export_usd = train_script("export_usd")
    with pytest.raises(SystemExit, match=r"unknown clips \['proc/no_such/000'\]; see python train/dataset.py list"):
        export_usd.main(export_usd.Args(clips=("proc/weight_shift/000", "proc/no_such/000"), dataset=ONE_SEED,
                                        out=tmp_path / "x.usdc"))
