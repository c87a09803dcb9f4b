"""The paper's data filter: no human-object interaction, no terrain, no clip shorter than 10 frames.

AMASS-style exclusion lists (PHC's) are not available offline, so interaction is detected from the words of a
clip's name and source path (``sub3_largebox_003_mj`` -> ``sub``, ``largebox``, ``mj``; ``fallAndGetUp1`` ->
``fall``, ``and``, ``get``, ``up``), matched whole against keyword patterns, plus an optional user exclusion file.
Matching whole words rather than substrings keeps ``position`` clear of ``sit`` and ``step_rotate_idle`` clear of
``stairs``.
"""

from __future__ import annotations

import fnmatch
import re
from dataclasses import dataclass
from pathlib import Path

from unitracker.motion.clip import MotionClip

__all__ = [
    "DEFAULT_EXCLUSION_KEYWORDS",
    "DroppedClip",
    "FilterConfig",
    "FilterReport",
    "exclusion_reason",
    "filter_clips",
    "name_words",
    "read_exclusion_file",
]

DEFAULT_EXCLUSION_KEYWORDS: tuple[tuple[str, str], ...] = (
    # Objects and furniture ("\w*box" covers largebox, smallbox, ...).
    (r"\w*box(es)?|objs?|objects?|props?|\w*balls?|cups?|bottles?|doors?|suitcases?", "object"),
    (r"chairs?|tables?|desks?|sofas?|couch|bench(es)?|beds?|stools?|shel(f|ves)", "furniture"),
    # Interactions with an object or a support.
    (r"carry(ing)?|carries|carried|lift(s|ing|ed)?|push(es|ing|ed)?|pull(s|ing|ed)?|pick(s|ing|ed|up)?", "interaction"),
    (r"sit(s|ting)?|sat|seated|lean(s|ing|ed)?|grab(s|bing|bed)?|throw(s|ing|n)?|catch(es|ing)?", "interaction"),
    # Non-flat terrain and climbing.
    (r"stairs?|stairway|staircase|upstairs|downstairs|ladders?|slopes?|ramps?|hills?", "terrain"),
    (r"climb(s|ing|ed)?|terrain|uneven|platforms?|vault(s|ing)?", "terrain"),
    # Datasets made entirely of human-object interaction.
    (r"omomo|intermimic|behave", "object dataset"),
)
"""(pattern, category) pairs; a pattern must match one whole lower-case word of the name or source."""


@dataclass(frozen=True)
class FilterConfig:
    """What :func:`filter_clips` drops."""

    keywords: tuple[tuple[str, str], ...] = DEFAULT_EXCLUSION_KEYWORDS
    """(regular expression, category) pairs matched against whole words of clip names and sources."""
    min_frame_count: int = 10
    """Clips with fewer frames are dropped (the paper's bound)."""
    exclusion_file: Path | None = None
    """A user exclusion list: one clip name or glob pattern per line (matched against the clip's name and
    source), ``#`` starts a comment."""


@dataclass(frozen=True)
class DroppedClip:
    """A clip the filter removed."""

    name: str
    """The clip's name."""
    reason: str
    """Why, e.g. ``"object: word 'largebox'"`` or ``"7 frames < 10"``."""


@dataclass(frozen=True)
class FilterReport:
    """The outcome of :func:`filter_clips`."""

    kept: tuple[MotionClip, ...]
    """Clips that passed, in input order."""
    dropped: tuple[DroppedClip, ...]
    """Clips that were removed, in input order, with the reason."""

    def summary(self) -> str:
        """One line per dropped clip."""
        lines = [f"kept {len(self.kept)} clips, dropped {len(self.dropped)}"]
        lines += [f"  dropped {d.name}: {d.reason}" for d in self.dropped]
        return "\n".join(lines)


def name_words(text: str) -> list[str]:
    """Lower-case words of a name or path: split at non-letters and at camel-case boundaries."""
    words = []
    for chunk in re.split(r"[^A-Za-z]+", text):
        words += re.findall(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+", chunk)
    return [w.lower() for w in words if w]


def read_exclusion_file(path: str | Path) -> tuple[str, ...]:
    """The patterns of a user exclusion list (see :attr:`FilterConfig.exclusion_file`)."""
    patterns = []
    for line in Path(path).read_text().splitlines():
        entry = line.split("#", 1)[0].strip()
        if entry:
            patterns.append(entry)
    return tuple(patterns)


def exclusion_reason(
    name: str, source: str = "", *, config: FilterConfig = FilterConfig(), user_patterns: tuple[str, ...] = ()
) -> str | None:
    """Why a clip of this name and source is excluded as interaction/terrain, or ``None`` if it is not.

    Args:
        name: Clip name, e.g. ``sub3_largebox_003_mj``.
        source: Source path or tag (its words count too).
        config: The keyword patterns.
        user_patterns: Patterns of a user exclusion list (glob, matched against the name, the source and the name's
            last path component).
    """
    candidates = [name, source, name.rsplit("/", 1)[-1]]
    for pattern in user_patterns:
        if any(c and fnmatch.fnmatchcase(c, pattern) for c in candidates):
            return f"user exclusion list: {pattern!r}"
    words = name_words(name) + name_words(source)
    for pattern, category in config.keywords:
        regex = re.compile(pattern)
        for word in words:
            if regex.fullmatch(word):
                return f"{category}: word {word!r}"
    return None


def filter_clips(clips, *, config: FilterConfig = FilterConfig()) -> FilterReport:
    """Apply the paper's filter to clips: drop interaction/terrain (by name and source) and short clips.

    Args:
        clips: Iterable of :class:`MotionClip`.
        config: Keywords, minimum length and an optional user exclusion file.

    Returns:
        The kept clips and, for every dropped clip, the reason.
    """
    user_patterns = read_exclusion_file(config.exclusion_file) if config.exclusion_file is not None else ()
    kept, dropped = [], []
    for clip in clips:
        reason = exclusion_reason(clip.name, clip.source, config=config, user_patterns=user_patterns)
        if reason is None and clip.frame_count < config.min_frame_count:
            reason = f"{clip.frame_count} frames < {config.min_frame_count}"
        if reason is None:
            kept.append(clip)
        else:
            dropped.append(DroppedClip(clip.name, reason))
    return FilterReport(tuple(kept), tuple(dropped))
