"""One step of the whole-body IK: the tasks' QP under the limits, solved by daqp through qpsolvers.

It solves one step of given tasks and limits; it holds no goals and keeps no state.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pink
import qpsolvers
from pink.limits import Limit
from pink.tasks import Task

from motion.ik_limits import BOX_LIMITS
from motion.ik_model import DEFAULT_SOLVER, IKError


def solve(
    configuration: pink.Configuration,
    tasks: Sequence[Task],
    dt: float,
    limits: Sequence[Limit] = (),
    constraints: Sequence[Task] = (),
    *,
    damping: float = 1e-6,
    solver: str = DEFAULT_SOLVER,
) -> np.ndarray:
    """One differential IK step: the velocity (tangent, per second) that best serves `tasks` for `dt`
    under `limits` (inequalities) and `constraints` (tasks held exactly). Raises IKError if none exists.

    The QP is pink's (the same objective, limits and equalities as `pink.solve_ik`), with its box
    limits passed as bounds.
    """
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    nv = configuration.model.nv
    H = damping * np.eye(nv)
    c = np.zeros(nv)
    for task in tasks:
        Ht, ct = task.compute_qp_objective(configuration)
        H += Ht
        c += ct
    lb, ub = np.full(nv, -np.inf), np.full(nv, np.inf)
    G_rows, h_rows = [], []
    for limit in limits:
        got = limit.compute_qp_inequalities(configuration, dt)
        if got is None:
            continue
        G, h = got
        if isinstance(limit, BOX_LIMITS):
            k = len(limit.indices)
            ub[limit.indices] = np.minimum(ub[limit.indices], h[:k])
            lb[limit.indices] = np.maximum(lb[limit.indices], -h[k:])
        else:
            G_rows.append(G)
            h_rows.append(h)
    A = b = None
    if constraints:
        A = np.vstack([t.compute_jacobian(configuration) for t in constraints])
        b = np.concatenate([-t.gain * t.compute_error(configuration) for t in constraints])
    problem = qpsolvers.Problem(
        H, c, np.vstack(G_rows) if G_rows else None, np.concatenate(h_rows) if h_rows else None, A, b, lb, ub
    )
    result = qpsolvers.solve_problem(problem, solver=solver)
    if not result.found or result.x is None:
        raise IKError("the IK step has no solution: the limits and the held frames contradict each other")
    if not np.all(np.isfinite(result.x)):
        raise IKError("the IK step is not finite")
    return result.x / dt
