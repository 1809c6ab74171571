# PX4 HIL_ACTUATOR_CONTROLS.controls[] -> eBee elevons and motor.
# Matches aircraft/ebee/px4_sitl.params (PWM_MAIN_FUNCn, read by SITL) and
# px4_hitl.params (HIL_ACT_FUNCn, read on a board in HITL): FUNC1 201 (servo 1
# = CA_SV_CS0, left elevon), FUNC2 202 (servo 2 = CA_SV_CS1, right elevon),
# FUNC3 101 (motor 1); checked by tests/test_px4_params.py. PX4 control
# allocation gives the left elevon a negative roll torque (CA_SV_CS0_TRQ_R -0.5)
# and both a positive pitch torque, i.e. +1 = trailing edge up, our convention.
# Motors come in 0..1 (PX4 >= 1.14); for an older PX4 that sends motors in
# -1..1 use {scale: 0.5, offset: 0.5}.
input: normalized
outputs:
  left_elevon:  {channel: 1}
  right_elevon: {channel: 2}
  throttle:     {channel: 3}
