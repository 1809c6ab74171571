<?xml version="1.0"?>
<!--
  Elevon mixer and servos of the cosim eBee.

  Inputs (JSBSim's usual conventions):
    fcs/elevator-cmd-norm  -1..1, + = trailing edge down (nose down)
    fcs/aileron-cmd-norm   -1..1, + = roll right
  Each elevon takes elevator +/- aileron and saturates at full travel (so a
  large pitch command leaves less roll authority, as on the real mixer), then a
  first-order servo lag (tau = 40 ms, a micro servo under load).
  Outputs, trailing edge down positive, in rad (max travel 20 deg):
    fcs/left-elevon-pos-rad, fcs/right-elevon-pos-rad
    fcs/elevator-sym-rad = (left + right) / 2, also written to fcs/elevator-pos-rad   (symmetric part, X8 delta_e)
    fcs/aileron-asym-rad = (left - right) / 2   (antisymmetric part, X8 delta_a)
-->
<system name="ebee_elevons">
  <property value="0.349">fcs/elevon-max-rad</property>
  <channel name="elevons">
    <summer name="fcs/left-elevon-mix">
      <input>fcs/elevator-cmd-norm</input>
      <input>fcs/aileron-cmd-norm</input>
      <clipto><min>-1</min><max>1</max></clipto>
    </summer>
    <summer name="fcs/right-elevon-mix">
      <input>fcs/elevator-cmd-norm</input>
      <input>-fcs/aileron-cmd-norm</input>
      <clipto><min>-1</min><max>1</max></clipto>
    </summer>
    <lag_filter name="fcs/left-elevon-servo">
      <input>fcs/left-elevon-mix</input>
      <c1>25.0</c1>
    </lag_filter>
    <lag_filter name="fcs/right-elevon-servo">
      <input>fcs/right-elevon-mix</input>
      <c1>25.0</c1>
    </lag_filter>
    <pure_gain name="fcs/left-elevon-pos-rad">
      <input>fcs/left-elevon-servo</input>
      <gain>fcs/elevon-max-rad</gain>
    </pure_gain>
    <pure_gain name="fcs/right-elevon-pos-rad">
      <input>fcs/right-elevon-servo</input>
      <gain>fcs/elevon-max-rad</gain>
    </pure_gain>
    <fcs_function name="fcs/elevator-sym-rad">
      <function>
        <product><value>0.5</value>
          <sum><property>fcs/left-elevon-pos-rad</property><property>fcs/right-elevon-pos-rad</property></sum>
        </product>
      </function>
      <output>fcs/elevator-pos-rad</output>
    </fcs_function>
    <fcs_function name="fcs/aileron-asym-rad">
      <function>
        <product><value>0.5</value>
          <difference><property>fcs/left-elevon-pos-rad</property><property>fcs/right-elevon-pos-rad</property></difference>
        </product>
      </function>
    </fcs_function>
  </channel>
</system>
