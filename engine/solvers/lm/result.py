"""The LM fit's result (:class:`LMResult`), apart from the fit (:mod:`engine.solvers.lm.fit`)."""

from __future__ import annotations

from dataclasses import dataclass

from ..base import FitResult


@dataclass
class LMResult(FitResult):
    """:class:`engine.solvers.base.FitResult` plus the hand size and the final objective.

    Attributes
    ----------
    hand_length_mm : float
        Estimated hand length (the rig's when the scale is not estimated).
    cost : float
        Final objective (mm^2, robust), at full resolution.
    widened : bool
        The fit from rest looked lost after the normal search and the widened search ran
        (:mod:`engine.solvers.lm.widen`); ``lost`` says whether it still looks lost.
    slack : (n,) float64 or None
        The shape slack's final factors - 1 (:mod:`engine.solvers.lm.slack`), None without its
        stage: what a tracker carries to the next frame (``LMFit(slack_start=...)``).
    """

    hand_length_mm: float = float("nan")
    cost: float = float("nan")
    widened: bool = False
    slack: object = None

    def stats(self) -> dict:
        s = super().stats()
        s.update(hand_length_mm=round(self.hand_length_mm, 3), cost=round(self.cost, 6))
        return s
