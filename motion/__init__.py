"""Motion generators and planners the skills share: whole-body IK, the Jacobian transpose, the
sparse reachable map (SRM), the end-effector velocity line, keyframes, walking (footsteps, ZMP
preview, swing arcs, leg IK, the supervised walker), odometry, arm path planning and clearance.

They compute motions and plans; they send requests only through the supervisor's client and
never import a skill or the executive.
"""
