# ArduPlane SITL (JSON backend) servo outputs -> eBee elevons and motor.
# Matches aircraft/ebee/ardupilot.parm: SERVO1_FUNCTION 77 (elevon left),
# SERVO2_FUNCTION 78 (elevon right), SERVO3_FUNCTION 70 (throttle).
# ArduPilot's SITL flying-wing convention (libraries/SITL/SIM_Plane.cpp:
# aileron = (ch2 - ch1)/2, elevator = (ch2 + ch1)/2) means a PWM above trim
# raises the trailing edge of either elevon, which is our + direction, so
# neither channel is reversed here. If a servo is reversed on the aircraft
# (SERVOn_REVERSED 1), ArduPilot already flips its PWM: do not flip it again.
input: pwm
outputs:
  left_elevon:  {channel: 1, pwm_min: 1000, pwm_trim: 1500, pwm_max: 2000}
  right_elevon: {channel: 2, pwm_min: 1000, pwm_trim: 1500, pwm_max: 2000}
  throttle:     {channel: 3, pwm_min: 1000, pwm_trim: 1500, pwm_max: 2000}
