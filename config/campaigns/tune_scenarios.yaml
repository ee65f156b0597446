# Scenario sets of `wmm tune` (--scenarios FILE): each scenario is a list of `--set` overrides of the base
# config (the same rules as `wmm run --set`: a double is written with a decimal point).
# scenarios: the study's objective is the worst of these (they span the conditions: the heaviest payload, the
# strongest disturbance, the worst model, both directions); held_out: never seen by the study, other points
# inside that span and combinations of them; the report checks the input config and best.yaml on them.
scenarios:
  nominal: []
  payload_2kg: ["sim.payload.mass=2.0"]
  strong_disturbance: ["sim.disturbance.amplitude=0.5", "sim.disturbance.coulomb=1.2"]
  light_model: ["controller.model.nominal_scale=0.7"]
  clockwise: ["reference.omega=-0.2"]
held_out:
  payload_1kg_clockwise: ["sim.payload.mass=1.0", "reference.omega=-0.2"]
  wide_circle: ["reference.radius=2.5"]
  disturbance_light_model: ["sim.disturbance.amplitude=0.4", "sim.disturbance.coulomb=1.0",
                            "controller.model.nominal_scale=0.8"]
  exact_model: ["controller.model.nominal_scale=1.0"]
