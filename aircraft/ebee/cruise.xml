<?xml version="1.0"?>
<!--
  Initial conditions for plain JSBSim: level cruise at 15.8 m/s, 100 m above
  sea level, heading north. Fly it with the trimmed controls cosim's own trim
  finds there (elevator 0.177, aileron 0.0165, throttle 0.518); the command
  line is in aircraft/ebee/README.md.
-->
<initialize name="cruise">
  <latitude unit="DEG"> 46.52 </latitude>
  <longitude unit="DEG"> 6.56 </longitude>
  <altitude unit="M"> 100.0 </altitude>
  <psi unit="DEG"> 0.0 </psi>
  <vt unit="FT/SEC"> 51.837 </vt>  <!-- 15.8 m/s -->
  <alpha unit="RAD"> 0.0185 </alpha>
  <gamma unit="DEG"> 0.0 </gamma>
  <running> -1 </running>
</initialize>
