"""Generating gated clips: draw, plan, solve, build, gate; retry deterministically; cache the default set."""

from __future__ import annotations

import hashlib
import zipfile
import zlib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from unitracker.motion.clip import MotionClip
from unitracker.motion.fk import clip_from_joints
from unitracker.motion.generator.families import FAMILIES, build_plan, family_spec
from unitracker.motion.generator.gates import DYNAMIC_LIMITS, GateLimits, GateReport, JointGates, gate_report
from unitracker.motion.generator.geometry import robot_geometry
from unitracker.motion.generator.ik import IKConfig, IKResult, solve_plan

__all__ = ["GENERATOR_VERSION", "LICENCE", "GateFailure", "GeneratorConfig", "cache_root", "clip_name",
           "generate_clip", "generate_clip_and_report", "generate_clips", "generate_default_clips",
           "source_digest"]

GENERATOR_VERSION = "2"
"""Version of the generator's output. Bump it whenever a change alters any generated array: it keys the cache
folder. Each cache file also records :func:`source_digest`, so that a file written by other code of the same
version (an edit that forgot the bump) is regenerated rather than served."""

LICENCE = "unitracker-generated (MIT)"
"""Licence tag of every procedural clip."""


@dataclass(frozen=True)
class GeneratorConfig:
    """How clips are generated and gated."""

    fps: float = 50.0
    """Frame rate of the clips [Hz]."""
    amplitude_scale: float = 1.0
    """Factor on every amplitude the families draw (1 for the default set)."""
    shrink: float = 0.85
    """Factor on the amplitudes at each new attempt after a clip fails a gate."""
    attempt_count: int = 6
    """Attempts per clip (each with its own sub-seed and a smaller amplitude) before giving up."""
    gates: GateLimits = field(default_factory=GateLimits)
    """The quality gates every returned clip meets."""
    ik: IKConfig = field(default_factory=IKConfig)
    """Weights and limits of the plan IK."""
    dynamic_gates: GateLimits = DYNAMIC_LIMITS
    """The gates of the dynamic (locomotion) families."""
    dynamic_ik: IKConfig = IKConfig(com_weight=1e7, limit_zone=0.04, iteration_count=40, smoothing_weight=100.0,
                                   root_orientation_weight=1000.0)
    """The plan IK of the dynamic families: the CoM held closer (its second differences set the ZMP), the knees
    free to straighten to 0.1 rad as in the real walks, and the pelvis held to its planned orientation (with the
    weight of the single-support families, runs and long walks tipped the pelvis 0.5–1.5 rad to reach the CoM
    target; the real walks and jogs keep it within ±0.26 rad)."""


class GateFailure(RuntimeError):
    """No attempt at a clip met the gates (the generator never returns a clip that fails one)."""

    def __init__(self, family: str, seed: int, failures: list[tuple[str, ...]]):
        self.family, self.seed, self.failures = family, seed, failures
        lines = "; ".join(f"attempt {i}: {', '.join(v)}" for i, v in enumerate(failures))
        super().__init__(f"procedural clip {clip_name(family, seed)} failed its gates in every attempt: {lines}")

    def __reduce__(self):
        return GateFailure, (self.family, self.seed, self.failures)


def clip_name(family: str, seed: int) -> str:
    """Dataset name of a procedural clip: ``proc/<family>/<seed:03d>``."""
    return f"proc/{family}/{seed:03d}"


def _rng(family: str, seed: int, attempt: int) -> np.random.Generator:
    """The random stream of one attempt: a function of (family, seed, attempt) only, so that clips do not depend
    on which others are generated or in what order (``crc32`` because Python's ``hash`` of a string changes
    between runs)."""
    return np.random.default_rng([zlib.crc32(family.encode()), int(seed), int(attempt)])


def _generate(family: str, seed: int, config: GeneratorConfig) -> tuple[MotionClip, GateReport, int, IKResult]:
    """The first attempt at ``(family, seed)`` that meets the gates, with its report, attempt and IK solution."""
    dynamic = family_spec(family).dynamic
    gates, ik = (config.dynamic_gates, config.dynamic_ik) if dynamic else (config.gates, config.ik)
    geometry = robot_geometry()
    failures: list[tuple[str, ...]] = []
    joint_gates = JointGates.of(gates, config.fps, geometry)
    for attempt in range(config.attempt_count):
        scale = config.amplitude_scale * config.shrink**attempt
        plan = build_plan(family, _rng(family, seed, attempt), scale, geometry, config.fps)
        stopped: list[str] = []

        def stop(joint_pos: np.ndarray) -> bool:
            """Stop the IK at the first frame that fails a joint gate (the clip would fail it)."""
            violation = joint_gates.violation(joint_pos)
            if violation is not None:
                stopped.append(f"{violation} at frame {len(joint_pos) - 1}, where the IK stopped")
            return violation is not None

        solved = solve_plan(plan, geometry, ik, stop=stop)
        if solved is None:
            failures.append(tuple(stopped))
            continue
        clip = _clip(family, seed, config.fps, solved.root_pos, solved.root_quat_xyzw, solved.joint_pos)
        report = gate_report(clip, limits=gates, geometry=geometry)
        violations = report.violations(gates)
        if not violations:
            return clip, report, attempt, solved
        failures.append(violations)
    raise GateFailure(family, seed, failures)


def _clip(family: str, seed: int, fps: float, root_pos: np.ndarray, root_quat_xyzw: np.ndarray,
          joint_pos: np.ndarray) -> MotionClip:
    return clip_from_joints(clip_name(family, seed), fps, root_pos, root_quat_xyzw, joint_pos,
                            source=f"procedural:{family}:seed={seed}", licence=LICENCE,
                            kinematics=robot_geometry().kinematics)


def generate_clip_and_report(family: str, seed: int, *,
                             config: GeneratorConfig = GeneratorConfig()) -> tuple[MotionClip, GateReport, int]:
    """The clip of ``(family, seed)``, its gate report and the attempt (0-based) that passed.

    Raises:
        KeyError: if ``family`` is not one of :data:`FAMILIES`.
        GateFailure: if no attempt meets ``config.gates``.
    """
    return _generate(family, seed, config)[:3]


def generate_clip(family: str, seed: int, *, config: GeneratorConfig = GeneratorConfig()) -> MotionClip:
    """The clip of ``(family, seed)``: deterministic, and meeting every gate of ``config.gates``.

    Raises:
        KeyError: if ``family`` is not one of :data:`FAMILIES`.
        GateFailure: if no attempt meets the gates.
    """
    return generate_clip_and_report(family, seed, config=config)[0]


@lru_cache(maxsize=1)
def source_digest() -> str:
    """SHA-256 (hex, 16 digits) of everything a generated clip depends on: this package's sources, the clip and
    FK modules, the robot tables, the G1 MJCF, and the MuJoCo version."""
    import mujoco

    import unitracker.motion.clip as clip_module
    import unitracker.motion.fk as fk_module
    import unitracker.robot as robot_module
    from unitracker.asset import G1_MJCF_PATH

    package = Path(__file__).resolve().parent
    files = sorted(package.glob("*.py")) + [Path(m.__file__) for m in (clip_module, fk_module, robot_module)]
    digest = hashlib.sha256(mujoco.__version__.encode())
    for path in files + [G1_MJCF_PATH]:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def cache_root() -> Path:
    """Folder of the cached default set: ``unitracker.fetch.cache_dir()/clips/procedural/<GENERATOR_VERSION>``."""
    from unitracker.fetch import cache_dir

    return cache_dir() / "clips" / "procedural" / GENERATOR_VERSION


def _cache_path(family: str, seed: int) -> Path:
    return cache_root() / family / f"{seed:03d}.npz"


def _load_cached(family: str, seed: int, fps: float) -> MotionClip | None:
    """The cached clip, rebuilt from its stored root pose and joints by the same FK as a fresh one (so the arrays
    are identical), or ``None`` if there is no usable cache file."""
    path = _cache_path(family, seed)
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as f:
            if (str(f["version"]) != GENERATOR_VERSION or str(f["source_digest"]) != source_digest()
                    or float(f["fps"]) != fps):
                return None
            root_pos, root_quat, joint_pos = f["root_pos"], f["root_quat_xyzw"], f["joint_pos"]
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None  # unreadable or partial: regenerate and overwrite it
    return _clip(family, seed, fps, root_pos, root_quat, joint_pos)


def _store(family: str, seed: int, fps: float, solved: IKResult) -> None:
    """Write the IK solution a clip was built from, atomically."""
    from unitracker.fileio import write_atomic

    write_atomic(_cache_path(family, seed), lambda f: np.savez(
        f, version=np.array(GENERATOR_VERSION), source_digest=np.array(source_digest()), fps=np.array(fps),
        root_pos=solved.root_pos, root_quat_xyzw=solved.root_quat_xyzw, joint_pos=solved.joint_pos))


def _generate_default(key: tuple[str, int], cache: bool) -> MotionClip | GateFailure:
    """The clip of ``key``, written to the cache if ``cache``, or the failure if no attempt meets the gates
    (returned rather than raised, so that a parallel build keeps the other clips). Each worker process writes its
    own clips' cache files: written by the parent, one after another, their flushes to disk would be a serial part
    of a parallel build."""
    try:
        clip, _, _, solved = _generate(*key, GeneratorConfig())
    except GateFailure as failure:
        return failure
    if cache:
        _store(*key, clip.fps, solved)
    return clip


def _obtain(key: tuple[str, int], cache: bool) -> MotionClip | GateFailure:
    """The clip of ``key`` from the cache (``cache`` and a usable file), else :func:`_generate_default`'s."""
    if cache and (clip := _load_cached(*key, GeneratorConfig().fps)) is not None:
        return clip
    return _generate_default(key, cache)


def generate_default_clips(*, seed_count: int = 25, families: tuple[str, ...] | None = None, cache: bool = True,
                           workers: int = 1, skip_failures: bool = False) -> list[MotionClip]:
    """The embedded default dataset: seeds ``0 .. seed_count-1`` of every family, family by family (see
    :func:`generate_clips` for the other arguments).

    Args:
        seed_count: Seeds per family.
        families: Families to generate (default: all of :data:`FAMILIES`).
    """
    families = FAMILIES if families is None else tuple(families)
    return generate_clips([(family, seed) for family in families for seed in range(seed_count)], cache=cache,
                          workers=workers, skip_failures=skip_failures)


def generate_clips(keys: list[tuple[str, int]], *, cache: bool = True, workers: int = 1,
                   skip_failures: bool = False) -> list[MotionClip]:
    """The clips of ``keys``, ``(family, seed)`` pairs, in that order.

    Args:
        keys: The clips to generate.
        cache: Read clips from, and write new ones to, :func:`cache_root` (the arrays are identical either way),
            each as soon as it is made, so that an interrupted build keeps what it made.
        workers: Processes generating the clips not in the cache and reading those in it (1 = in this process).
            They are started with ``spawn`` (safe next to threads and CUDA), so a script that passes more than 1
            needs the usual ``if __name__ == "__main__":`` guard. They take the clips to generate first, those of
            the dynamic families first, longest families first (a dynamic clip costs several quasi-static ones),
            one clip at a time, so that the last clips to finish are short ones; the clips do not depend on which
            process makes them.
        skip_failures: Leave out the (family, seed) pairs that no attempt makes pass the gates, instead of raising.
            Deterministic: the same pairs are left out every time.

    Raises:
        KeyError: if a family is unknown.
        GateFailure: if a clip cannot meet the gates (never for the shipped families and seeds).
    """
    keys = [(family, int(seed)) for family, seed in keys]
    for family in dict.fromkeys(family for family, _ in keys):
        family_spec(family)
    unique = list(dict.fromkeys(keys))
    clips: dict[tuple[str, int], MotionClip] = {}
    failed: dict[tuple[str, int], GateFailure] = {}

    def keep(key: tuple[str, int], result: MotionClip | GateFailure) -> None:
        if isinstance(result, GateFailure):
            failed[key] = result
        else:
            clips[key] = result

    if workers > 1 and len(unique) > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # A cached clip is rebuilt by FK and finite differences (about 11 ms for 600 frames), so the workers read
        # the cache too, after generating the clips it does not hold.
        def order(key: tuple[str, int]) -> tuple[bool, bool, float]:
            return (not (cache and _cache_path(*key).is_file()), *_expected_cost(key))

        with ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = {pool.submit(_obtain, key, cache): key for key in sorted(unique, key=order, reverse=True)}
            for future in as_completed(futures):
                keep(futures[future], future.result())
    else:
        for key in unique:
            keep(key, _obtain(key, cache))
    if failed and not skip_failures:
        raise next(failed[key] for key in keys if key in failed)
    return [clips[key] for key in keys if key in clips]


def _expected_cost(key: tuple[str, int]) -> tuple[bool, float]:
    """Sort key of a clip's generation time: dynamic families before quasi-static ones, then by the longest clip
    the family draws."""
    family = family_spec(key[0])
    return family.dynamic, family.max_duration
