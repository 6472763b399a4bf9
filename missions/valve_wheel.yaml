# The DRC Finals valve task: find the handwheel, walk up to it, grasp the rim, turn it a full
# turn counter-clockwise, let go and step back. `make run` runs this mission on its world.
# Check it with `hubo-drc validate missions/valve_wheel.yaml`; list the leaves with `hubo-drc nodes`.
schema_version: 1
name: valve_wheel
description: >
  Find the wheel, approach it under visual servoing, grasp, turn 360 deg counter-clockwise,
  release, retreat. Recovery: a lost valve is searched for again before the approach is retried;
  a failed grasp re-detects the valve and grasps again; a slipping grip is regrasped by turn_valve;
  a release the supervisor refuses (the turn rocked the robot onto one foot: one sole unloaded, so
  the support polygon is that sole) is tried again; the mission budget
  stops the robot safely.
world: ../sim_worlds/worlds/valve_wheel.yaml
tick_hz: 20
budget: 10 min
parameters:
  turn: {type: float, unit: deg, value: 360, min: 10, max: 720, doc: "how far to turn the wheel, counter-clockwise"}
blackboard:
  valve: {type: valve_estimate, doc: the valve as perception last confirmed it (odometry frame)}
  stance: {type: stance, doc: where approach chose to stand}
  grasp: {type: grasp, doc: the hand's hold on the rim}
tree:
  sequence:
    name: valve_task
    children:
      - retry:
          name: locate_and_approach
          attempts: 3
          child:
            sequence:
              name: find_then_walk
              children:
                - skill: {find_valve: , name: find}
                - skill: {approach: , name: walk_up, params: {placement: facing, facing_standoff: 0.5 m}, budget: 3 min}
      - retry:
          name: grasp_with_redetect
          attempts: 3
          child:
            sequence:
              name: see_then_grasp
              children:
                - selector:
                    name: valve_in_view
                    children:
                      - condition: {valve_known: , name: still_seen}
                      - skill: {find_valve: , name: find_again}
                - skill: {grasp: , name: grasp_rim, budget: 2 min}
      - skill: {turn_valve: , name: turn, params: {angle: $turn}, budget: 5 min}
      - retry:
          name: release_again
          attempts: 3
          child:
            skill: {release: , name: let_go}
      - skill: {retreat: , name: step_back}
