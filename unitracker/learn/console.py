"""The one-line console summary of a training iteration, in rsl_rl's spirit.

    it 120/3000 | 61.2k samples/s | 1.6 s | reward 0.412 | episode 187.3 steps | loss surrogate -0.0042 value 0.0113

Printed above the progress bar (``tqdm.write``, when a bar may be drawn) so the two do not tear each other apart;
the same values go to TensorBoard unabridged.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

__all__ = ["iteration_line", "print_line"]


def _number(value: float) -> str:
    """Four significant digits, thousands as ``k`` and millions as ``M`` above 10 000."""
    if not math.isfinite(value):
        return "-"
    for scale, suffix in ((1e6, "M"), (1e3, "k")):
        if abs(value) >= 10 * scale:
            return f"{value / scale:.1f}{suffix}"
    return f"{value:.4g}"


def iteration_line(iteration: int, iteration_count: int, scalars: Mapping[str, float], *, learner: str,
                   seconds: float) -> str:
    """One line: iteration, samples/s, the iteration's wall time, mean reward per step, mean episode length, losses.

    Args:
        iteration: Iterations done (1 after the first).
        iteration_count: Iterations the run is set to (``--iterations``).
        scalars: The iteration's TensorBoard scalars: ``perf/samples_per_s`` and the learner's
            ``<learner>/reward_mean``, ``<learner>/episode_length_mean`` [control steps] and ``<learner>/loss_*``
            (those absent are left out).
        learner: The learner's scalar prefix (``ppo``, ``dagger``).
        seconds: Wall time of the iteration [s].
    """
    parts = [f"it {iteration}/{iteration_count}"]
    if "perf/samples_per_s" in scalars:
        parts.append(f"{_number(scalars['perf/samples_per_s'])} samples/s")
    parts.append(f"{seconds:.2f} s")
    if f"{learner}/reward_mean" in scalars:
        parts.append(f"reward {_number(scalars[f'{learner}/reward_mean'])}")
    if f"{learner}/episode_length_mean" in scalars:
        parts.append(f"episode {_number(scalars[f'{learner}/episode_length_mean'])} steps")
    prefix = f"{learner}/loss_"
    losses = [f"{name[len(prefix):]} {_number(value)}" for name, value in scalars.items() if name.startswith(prefix)]
    if losses:
        parts.append("loss " + " ".join(losses))
    return " | ".join(parts)


def print_line(line: str, *, enabled: bool) -> None:
    """Print ``line`` (flushed) when ``enabled`` (the main process), above a tqdm bar if one is drawn."""
    if not enabled:
        return
    import sys

    try:
        from tqdm import tqdm
    except ImportError:
        print(line, flush=True)
        return
    tqdm.write(line, file=sys.stdout)
    sys.stdout.flush()
