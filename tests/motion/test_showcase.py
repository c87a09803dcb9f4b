"""The main job's clips: held out from the default set and from the corpus, every group, offline."""

from __future__ import annotations

import pytest

from unitracker.motion.corpus import CorpusConfig, EvaluationGroup, evaluation_group
from unitracker.motion.dataset import Split, split_groups
from unitracker.motion.generator.families import FAMILIES, LOCOMOTION_FAMILIES, WHOLE_BODY_FAMILIES
from unitracker.motion.showcase import ShowcaseConfig, corpus_seed_count_of, corpus_split, showcase


def test_corpus_split_is_the_split_over_every_corpus_seed():
    assert corpus_seed_count_of("walk") == CorpusConfig().locomotion_seed_count
    assert corpus_seed_count_of("dance") == CorpusConfig().whole_body_seed_count
    assert corpus_seed_count_of("squat") == CorpusConfig().static_seed_count
    splits = corpus_split("walk", range(100))
    assert sum(s is Split.TEST for s in splits.values()) == 20
    by_name = split_groups([f"proc/walk/{s:03d}" for s in range(100)])
    assert splits == {s: by_name[f"proc/walk/{s:03d}"] for s in range(100)}
    # Over only its first five seeds a family's split is another: three of the first five crouched walks are test
    # clips of the corpus, and one of them would be of the five alone.
    assert [s for s, split in corpus_split("crouch_walk", range(5)).items() if split is Split.TEST] == [0, 2, 3]
    alone = split_groups([f"proc/crouch_walk/{s:03d}" for s in range(5)])
    assert sum(split is Split.TEST for split in alone.values()) == 1
    with pytest.raises(ValueError, match="0-99"):
        corpus_split("walk", [100])


def test_showcase_holds_every_group_held_out_twice_and_says_why_real_clips_are_absent(monkeypatch):
    import unitracker.motion.sources as sources

    def download(wheel):
        raise AssertionError("the main job never downloads")

    monkeypatch.setattr(sources, "fetch_wheel", download)
    monkeypatch.setattr(sources, "cached_wheel", lambda wheel: None)
    monkeypatch.setattr(sources, "_from_cache", lambda *args: None)
    shown = showcase(ShowcaseConfig(embedded_per_family=1, corpus_seed_count=1))
    groups = [evaluation_group(shown.families[clip.name]) for clip in shown.clips]
    assert groups == sorted(groups, key=list(EvaluationGroup).index), "group by group"
    assert groups.count(EvaluationGroup.REAL) == 0 and "not in the user cache" in shown.real_note
    for clip in shown.clips:
        family, seed = clip.name.split("/")[1], int(clip.name.split("/")[2])
        assert corpus_split(family, [seed])[seed] is Split.TEST, clip.name
        if family in FAMILIES:  # and in the default set's own split
            assert split_groups([f"proc/{family}/{s:03d}" for s in range(25)])[clip.name] is Split.TEST
    families = [shown.families[clip.name].removeprefix("proc/") for clip in shown.clips]
    assert sorted(f for f in families if f in FAMILIES) == sorted(FAMILIES), "one clip of each embedded family"
    seed_zero = {f for f in LOCOMOTION_FAMILIES + WHOLE_BODY_FAMILIES if corpus_split(f, [0])[0] is Split.TEST}
    assert set(families) - set(FAMILIES) == seed_zero, "seed 0 of the corpus families whose test split holds it"
