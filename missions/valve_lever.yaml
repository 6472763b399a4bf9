# The DRC Trials ball valve: find the lever, walk up to it, push it down 90 deg with the whole
# body (the thesis's "jump on the valve", compliance faked by admittance on the wrist's
# force-torque sensor), then stand back.
schema_version: 1
name: valve_lever
description: >
  Find the lever, approach it under visual servoing, push it down 90 deg lowering the pelvis,
  retreat. A lost valve is searched for again before the approach is retried; a push that does
  not finish is retried once after re-detecting the lever (one already down is left as it is);
  standing up that the supervisor refuses (the push left the robot on one foot) is tried again
  (its own motion lets the robot settle).
world: ../sim_worlds/worlds/valve_lever.yaml
tick_hz: 20
budget: 8 min
parameters:
  turn: {type: float, unit: deg, value: 90, min: 5, max: 90, doc: how far to push the lever down}
blackboard:
  valve: {type: valve_estimate, doc: the valve as perception last confirmed it (odometry frame)}
  stance: {type: stance, doc: where approach chose to stand}
tree:
  sequence:
    name: lever_task
    children:
      - retry:
          name: locate_and_approach
          attempts: 3
          child:
            sequence:
              name: find_then_walk
              children:
                - skill: {find_valve: , name: find}
                - skill: {approach: , name: walk_up, params: {placement: lever}, budget: 3 min}
      - retry:
          name: push_with_redetect
          attempts: 2
          child:
            sequence:
              name: see_then_push
              children:
                - selector:
                    name: lever_in_view
                    children:
                      - condition: {valve_known: , name: still_seen}
                      - skill: {find_valve: , name: find_again}
                - skill: {push_lever: , name: push_down, params: {angle: $turn}, budget: 2 min}
      - retry:
          name: stand_up_again
          attempts: 3
          child:
            skill: {home: , name: stand_up}
      - skill: {retreat: , name: step_back}
