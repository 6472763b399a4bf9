# A small mission using only the built-in leaves: a template for the format.
# Check it with: hubo-drc validate missions/wait_and_look.yaml
schema_version: 1
name: wait_and_look
description: Wait, then succeed unless the (fixed) condition says no; retried twice.
world: ../sim_worlds/worlds/valve_wheel.yaml
tick_hz: 20
budget: 2 min
parameters:
  settle: {type: float, unit: s, value: 1.5, min: 0, max: 10, doc: time to stand still first}
tree:
  sequence:
    name: main
    children:
      - action: {wait: , name: settle, params: {duration: $settle}}
      - retry:
          attempts: 2
          child:
            guard:
              condition: {condition: {is: , params: {value: true}}}
              child: {action: {wait: , params: {duration: 500 ms}, budget: 2 s}}
