"""push_lever's phases and the moves between them: the one place its state machine is declared.

It declares; the skill (`skills.push_lever`) and its way back (`skills.push_lever_back`) move by it.
"""

from __future__ import annotations

import enum


class Phase(enum.StrEnum):
    """The push's phases, in order (see the module's docstring); lift to stand is the way back."""

    LOOK = "look"
    PLAN = "plan"
    RAISE = "raise"
    OVER = "over"
    ABOVE = "above"
    DESCEND = "descend"
    CONFIRM = "confirm"
    PUSH = "push"
    LIFT = "lift"
    RETREAT = "retreat"
    CLEAR = "clear"
    STAND = "stand"


#: Every phase after look may end in stand: a failure with the hand off the valve stands up at once.
#: A failure with the hand near the valve lifts off first (descend, confirm, push -> lift); a step of
#: the way back that is refused or out of reach is skipped (lift -> clear, anything -> stand).
TRANSITIONS: dict[Phase, tuple[Phase, ...]] = {
    Phase.LOOK: (Phase.PLAN,),
    Phase.PLAN: (Phase.RAISE, Phase.OVER, Phase.STAND),
    Phase.RAISE: (Phase.OVER, Phase.STAND),
    Phase.OVER: (Phase.ABOVE, Phase.STAND),
    Phase.ABOVE: (Phase.DESCEND, Phase.STAND),
    Phase.DESCEND: (Phase.PUSH, Phase.CONFIRM, Phase.LIFT, Phase.STAND),
    Phase.CONFIRM: (Phase.PUSH, Phase.LIFT, Phase.STAND),
    Phase.PUSH: (Phase.LIFT, Phase.STAND),
    Phase.LIFT: (Phase.RETREAT, Phase.CLEAR, Phase.STAND),
    Phase.RETREAT: (Phase.CLEAR, Phase.STAND),
    Phase.CLEAR: (Phase.STAND,),
    Phase.STAND: (),
}
STANDING_BACK = frozenset({Phase.LIFT, Phase.RETREAT, Phase.CLEAR, Phase.STAND})
#: Phases that end, on a failure, by standing up straight: the hand is not near the handle yet.
HAND_CLEAR = frozenset({Phase.PLAN, Phase.RAISE, Phase.OVER, Phase.ABOVE})
