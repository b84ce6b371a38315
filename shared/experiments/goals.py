"""The goals of an experiment as its JSON gives them: ``{"goal", "measured", "met"}`` each.

Every ``reproduce`` result has such a ``goals`` list, so a pipeline can check
``all(g["met"] for g in result["goals"])`` whatever the experiment.
"""

from __future__ import annotations

from collections.abc import Sequence


def goal_lines(goals: Sequence[dict]) -> list[str]:
    """One line per goal: ``goal MET: <goal> (ours <measured>)`` or ``goal MISSED: ...``."""
    return [f"goal {'MET ' if g['met'] else 'MISSED'}: {g['goal']} (ours {g['measured']:.4g})"
            for g in goals]
