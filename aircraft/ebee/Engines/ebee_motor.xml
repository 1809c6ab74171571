<?xml version="1.0"?>
<!--
  Outrunner brushless motor of an eBee-class aircraft (cosim model), driven by
  an ESC from a 3S LiPo.  JSBSim's FGBrushLessDCMotor uses the three-constant
  motor model (Kv, coil resistance Rm, no-load current I0); the voltage it
  applies is maxvolts * throttle, so the cosim wrapper scales the throttle by
  (battery terminal voltage / maxvolts): maxvolts is the full 3S pack, 12.6 V.
-->
<brushless_dc_motor name="ebee_motor">
  <maxvolts> 12.6 </maxvolts>
  <velocityconstant> 1650 </velocityconstant>
  <coilresistance> 0.20 </coilresistance>
  <noloadcurrent> 0.5 </noloadcurrent>
</brushless_dc_motor>
