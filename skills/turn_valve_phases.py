"""turn_valve's phases and the transitions between them, in one place (skills.phases.PhaseMachine
enforces them). It names the phases; what each does is the skill's.
"""

from __future__ import annotations

import enum


class Phase(enum.StrEnum):
    """The turn's phases; a cycle is grasp -> rest -> plan -> turning -> letgo -> rest -> backoff."""

    LOOK = "look"  # a valve estimate to count the turn by (a lever is handed to push_lever)
    LEVER = "lever"  # push_lever runs the rest
    GRASP = "grasp"  # the grasp skill runs, the rim seen before the arm rose
    REST = "rest"  # the hand still: the angle read at rest
    PLAN = "plan"  # the arc solved and sent
    TURNING = "turning"  # the hand along the rim
    LETGO = "letgo"  # the fingers open on the rim
    BACKOFF = "backoff"  # the open hand off the rim, then a regrasp or the end


TRANSITIONS: dict[Phase, tuple[Phase, ...]] = {
    Phase.LOOK: (Phase.LEVER, Phase.REST),
    Phase.LEVER: (),
    Phase.GRASP: (Phase.REST,),
    Phase.REST: (Phase.PLAN, Phase.GRASP, Phase.LETGO, Phase.BACKOFF),
    Phase.PLAN: (Phase.TURNING,),
    Phase.TURNING: (Phase.PLAN, Phase.LETGO),
    Phase.LETGO: (Phase.REST,),
    Phase.BACKOFF: (Phase.GRASP,),
}
