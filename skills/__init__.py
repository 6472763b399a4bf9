"""Skills (find the valve, approach, grasp, turn, push, release, retreat) and their contract.

A skill reads hubo-state and perception and moves the robot only by motion requests to the
supervisor; the motion generators and planners it uses live in `motion/`. Skills never write
`hubo-ref` and never read the simulator.
"""
