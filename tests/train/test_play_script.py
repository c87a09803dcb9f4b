"""train/play.py headless: a checkpoint on a clip recorded with its reference ghost, as unitracker's USD rollout and
through a Newton viewer (the GL window's code path) that writes its own recording."""

from __future__ import annotations

import json
from pathlib import Path

from unitracker.motion.dataset import DatasetConfig

ONE_SEED = DatasetConfig(seed_count=1, real=False)

SHIPPED_STUDENT = Path(__file__).resolve().parents[2] / "checkpoints" / "student.pt"
CLIP = "proc/weight_shift/000"


def test_play_writes_a_usd_rollout_with_ghosts_headless(train_script, device, tmp_path, capsys, monkeypatch):
    from pxr import Usd

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    play = train_script("play")
    out = tmp_path / "play.usdc"
    record = play.main(play.Args(checkpoint=SHIPPED_STUDENT, clips=(CLIP,), out=out, dataset=ONE_SEED, device=device))
    printed = capsys.readouterr().out
    assert record == json.loads(printed.strip().splitlines()[-1])
    assert record["viewer"] == "usd" and record["out"] == str(out), "no display: auto records a USD file"
    assert f"{CLIP}: tracked after" in printed
    stage = Usd.Stage.Open(str(out))
    assert stage.GetEndTimeCode() - stage.GetStartTimeCode() + 1 == record["frames"] > 100
    names = {p.GetName() for p in stage.Traverse()}
    assert {"robot", "ghost", "pelvis"} <= names


def test_play_draws_robots_and_ghosts_in_a_newton_viewer(train_script, device, tmp_path, capsys):
    import newton.viewer
    from pxr import Usd

    play = train_script("play")
    out = tmp_path / "newton_viewer.usda"
    viewer = newton.viewer.ViewerUSD(str(out), fps=50, num_frames=6)  # stops after 6 frames, as a closed window
    record = play.main(play.Args(checkpoint=SHIPPED_STUDENT, clips=(CLIP,), dataset=ONE_SEED, device=device),
                       viewer=viewer)
    assert "viewer closed" in capsys.readouterr().out
    assert record["viewer"] == "ViewerUSD" and record["frames"] == 6
    stage = Usd.Stage.Open(str(out))
    paths = [str(p.GetPath()) for p in stage.Traverse()]
    assert any("ghost" in p and "bodies" in p for p in paths) and any("ghost" in p and "bones" in p for p in paths)
    assert any(p.startswith("/root/model/shapes/") for p in paths), "the robot's own model is drawn"


def test_play_loops_until_the_viewer_closes(train_script, device, capsys):
    import newton.viewer

    play = train_script("play")
    viewer = newton.viewer.ViewerNull(num_frames=230)  # past the clip's 204 frames: the second pass is cut
    record = play.main(play.Args(checkpoint=SHIPPED_STUDENT, clips=(CLIP,), dataset=ONE_SEED, device=device, loop=True),
                       viewer=viewer)
    printed = capsys.readouterr().out
    assert f"{CLIP}: tracked after" in printed and "viewer closed" in printed
    assert record["frames"] == 230
