"""The whole-body IK's limits beyond pink's boxes: the centre of mass over the support polygon (already
shrunk by the margin), as linear inequalities on the step; and which of pink's limits are boxes.

It builds constraints; it solves nothing.
"""

from __future__ import annotations

import numpy as np
import pink
import pinocchio as pin
from pink.limits import ConfigurationLimit, Limit, VelocityLimit


class SupportPolygonLimit(Limit):
    """The COM's floor projection stays inside a convex polygon (already shrunk by the margin).

    Edge i (inward normal n_i, offset c_i: inside is n_i . x >= c_i) after the step:
    n_i . (com + J_com dq) >= c_i, i.e. -n_i J_com dq <= n_i . com - c_i.
    """

    def __init__(self, polygon: np.ndarray):
        poly = np.asarray(polygon, dtype=float)
        if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
            raise ValueError("the support polygon, shrunk by the COM margin, has vanished: no COM can be kept inside")
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1) / np.linalg.norm(edges, axis=1)[:, None]
        self.polygon = poly
        self.normals = normals
        self.offsets = np.einsum("ij,ij->i", normals, poly)

    def compute_qp_inequalities(self, configuration: pink.Configuration, dt: float) -> tuple[np.ndarray, np.ndarray]:
        Jc = pin.jacobianCenterOfMass(configuration.model, configuration.data, configuration.q)
        com = configuration.data.com[0]
        return -self.normals @ Jc[:2], self.normals @ com[:2] - self.offsets


#: pink's joint limits are boxes on dq; handing them to the solver as bounds, not as 4 x nv rows
#: of G, is what keeps the step's QP small (daqp treats bounds apart from general constraints).
BOX_LIMITS = (ConfigurationLimit, VelocityLimit)
