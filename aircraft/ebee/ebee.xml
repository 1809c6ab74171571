<?xml version="1.0"?>
<!--
  cosim eBee: a JSBSim model of a senseFly eBee-class flying wing.

  Geometry and mass: span 0.96 m, wing area 0.25 m^2 (mean chord S/b = 0.26 m),
  0.69 kg with payload, elevons, electric pusher propeller.

  Aerodynamics: the non-dimensional coefficients of the Skywalker X8 flying
  wing published by
    K. Gryte, R. Hann, M. Alam, J. Rohac, T. A. Johansen, T. I. Fossen,
    "Aerodynamic modeling of the Skywalker X8 Fixed-Wing Unmanned Aerial
    Vehicle", Int. Conf. on Unmanned Aircraft Systems (ICUAS), Dallas, 2018;
    parameter set in the public repository github.com/krisgry/x8
  applied to eBee geometry: non-dimensional coefficients carry over between
  geometrically similar wings, and JSBSim dimensionalises them with this
  model's qbar, S, b and c (rates are non-dimensionalised with b/2V and c/2V
  as in the paper).  Departures from the paper, each marked below:
    * a stall break added to CL(alpha) (the paper's model is linear) with
      CLmax ~0.51, so a 0.69 kg eBee stalls near 9.5 m/s;
    * Cn_r multiplied by 6, as the X8 authors did for flight realism;
    * a CD0 increment for the eBee's camera pod and lower Reynolds number.
  Sign conventions as in the paper: delta_e > 0 trailing edge down,
  delta_a > 0 rolls right; both are the symmetric/antisymmetric elevon parts.
-->
<fdm_config name="ebee" version="2.0" release="ALPHA"
            xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
            xsi:noNamespaceSchemaLocation="http://jsbsim.sourceforge.net/JSBSim.xsd">

  <fileheader>
    <author>cosim</author>
    <description>eBee-class electric flying wing, coefficients scaled from the Skywalker X8 (Gryte et al., ICUAS 2018)</description>
    <reference refID="Gryte2018" author="Gryte, Hann, Alam, Rohac, Johansen, Fossen"
               title="Aerodynamic modeling of the Skywalker X8 Fixed-Wing Unmanned Aerial Vehicle" date="2018"/>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 0.25 </wingarea>
    <wingspan unit="M"> 0.96 </wingspan>
    <chord unit="M"> 0.2604 </chord>
    <htailarea unit="M2"> 0 </htailarea>
    <htailarm unit="M"> 0 </htailarm>
    <vtailarea unit="M2"> 0 </vtailarea>
    <vtailarm unit="M"> 0 </vtailarm>
    <!-- Structural frame: x aft, y right, z up, origin at the nose. The
         moment reference point sits at the centre of gravity, so the X8
         moment coefficients (given about the CG) apply unchanged. -->
    <location name="AERORP" unit="M"> <x> 0.20 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> 0.05 </x> <y> 0 </y> <z> 0.02 </z> </location>
    <location name="VRP" unit="M"> <x> 0.20 </x> <y> 0 </y> <z> 0 </z> </location>
  </metrics>

  <mass_balance>
    <!-- Inertia of a 0.96 m foam wing (~0.34 kg spread over the span, rod
         approximation m b^2 / 12 = 0.026) plus a central body with battery
         and payload; Izz ~ Ixx + Iyy for a flat airframe. -->
    <ixx unit="KG*M2"> 0.028 </ixx>
    <iyy unit="KG*M2"> 0.010 </iyy>
    <izz unit="KG*M2"> 0.037 </izz>
    <ixz unit="KG*M2"> 0.0 </ixz>
    <emptywt unit="KG"> 0.69 </emptywt>
    <location name="CG" unit="M"> <x> 0.20 </x> <y> 0 </y> <z> 0 </z> </location>
  </mass_balance>

  <ground_reactions>
    <!-- Belly skid and wing tips: only so that a crash ends on the ground. -->
    <contact type="STRUCTURE" name="BELLY">
      <location unit="M"> <x> 0.15 </x> <y> 0 </y> <z> -0.04 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 400 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 20 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="LEFT_TIP">
      <location unit="M"> <x> 0.35 </x> <y> -0.48 </y> <z> 0 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 400 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 20 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="RIGHT_TIP">
      <location unit="M"> <x> 0.35 </x> <y> 0.48 </y> <z> 0 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 400 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 20 </damping_coeff>
    </contact>
  </ground_reactions>

  <propulsion>
    <engine file="ebee_motor">
      <thruster file="ebee_prop">
        <location unit="M"> <x> 0.45 </x> <y> 0 </y> <z> 0 </z> </location>
        <orient unit="DEG"> <roll> 0 </roll> <pitch> 0 </pitch> <yaw> 0 </yaw> </orient>
        <sense> 1 </sense>
        <p_factor> 0 </p_factor>
      </thruster>
    </engine>
  </propulsion>

  <system file="ebee_elevons"/>

  <aerodynamics>

    <axis name="LIFT">
      <function name="aero/force/lift_alpha">
        <description>Lift due to alpha: X8 CL0 = 0.0867, CL_alpha = 4.02 /rad up to
          alpha ~0.08 rad, then a stall break to CLmax 0.51 at 0.12 rad (cosim addition)</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <table>
            <independentVar lookup="row">aero/alpha-rad</independentVar>
            <tableData>
              -0.60  -0.55
              -0.30  -0.42
              -0.15  -0.46
              -0.10  -0.3153
               0.00   0.0867
               0.08   0.4083
               0.10   0.4750
               0.12   0.5100
               0.14   0.5000
               0.17   0.4500
               0.22   0.4100
               0.35   0.4600
               0.60   0.6000
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/lift_q">
        <description>Lift due to pitch rate: X8 CL_q = 3.87</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/ci2vel</property>
          <property>velocities/q-aero-rad_sec</property>
          <value>3.87</value>
        </product>
      </function>
      <function name="aero/force/lift_de">
        <description>Lift due to symmetric elevon: X8 CL_de = 0.2783 /rad</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>fcs/elevator-sym-rad</property>
          <value>0.2783</value>
        </product>
      </function>
    </axis>

    <axis name="DRAG">
      <function name="aero/force/drag_alpha">
        <description>Drag vs alpha: X8 CD0 = 0.0197, CD_alpha1 = 0.0791, CD_alpha2 = 1.06
          inside the linear range, rising steeply after the stall (cosim addition)</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <table>
            <independentVar lookup="row">aero/alpha-rad</independentVar>
            <tableData>
              -0.60   0.600
              -0.30   0.120
              -0.15   0.0316
              -0.10   0.0223
              -0.05   0.0184
               0.00   0.0197
               0.05   0.0263
               0.10   0.0382
               0.12   0.0444
               0.15   0.0700
               0.20   0.1200
               0.35   0.2800
               0.60   0.6000
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/drag_pod">
        <description>CD0 increment for the eBee's payload pod and its lower Reynolds
          number (cosim tuning so level cruise at 15.8 m/s draws ~30 W)</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <value>0.006</value>
        </product>
      </function>
      <function name="aero/force/drag_beta">
        <description>Drag due to sideslip: X8 CD_beta2 = 0.148</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/beta-rad</property>
          <property>aero/beta-rad</property>
          <value>0.148</value>
        </product>
      </function>
      <function name="aero/force/drag_de">
        <description>Drag due to elevon deflection: X8 CD_de = 0.0633 /rad^2 (on both parts)</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <value>0.0633</value>
          <sum>
            <product><property>fcs/elevator-sym-rad</property><property>fcs/elevator-sym-rad</property></product>
            <product><property>fcs/aileron-asym-rad</property><property>fcs/aileron-asym-rad</property></product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/force/side">
        <description>Side force: X8 CY_beta = -0.224, CY_p = -0.137, CY_r = 0.0839, CY_da = 0.0433</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <sum>
            <product><value>-0.224</value><property>aero/beta-rad</property></product>
            <product><value>-0.137</value><property>aero/bi2vel</property><property>velocities/p-aero-rad_sec</property></product>
            <product><value>0.0839</value><property>aero/bi2vel</property><property>velocities/r-aero-rad_sec</property></product>
            <product><value>0.0433</value><property>fcs/aileron-asym-rad</property></product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/moment/roll">
        <description>Roll: X8 Cl_beta = -0.0849, Cl_p = -0.404, Cl_r = 0.0555, Cl_da = 0.120</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <sum>
            <product><value>-0.0849</value><property>aero/beta-rad</property></product>
            <product><value>-0.404</value><property>aero/bi2vel</property><property>velocities/p-aero-rad_sec</property></product>
            <product><value>0.0555</value><property>aero/bi2vel</property><property>velocities/r-aero-rad_sec</property></product>
            <product><value>0.120</value><property>fcs/aileron-asym-rad</property></product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/moment/pitch">
        <description>Pitch: X8 Cm0 = 0.0227, Cm_alpha = -0.463, Cm_q = -1.30, Cm_de = -0.229</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/cbarw-ft</property>
          <sum>
            <value>0.0227</value>
            <product><value>-0.463</value><property>aero/alpha-rad</property></product>
            <product><value>-1.3012</value><property>aero/ci2vel</property><property>velocities/q-aero-rad_sec</property></product>
            <product><value>-0.2292</value><property>fcs/elevator-sym-rad</property></product>
          </sum>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/moment/yaw">
        <description>Yaw: X8 Cn_beta = 0.0283, Cn_p = 0.0044, Cn_r = -0.012 x 6 (as the X8
          authors did), Cn_da = -0.0034</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <sum>
            <product><value>0.0283</value><property>aero/beta-rad</property></product>
            <product><value>0.0044</value><property>aero/bi2vel</property><property>velocities/p-aero-rad_sec</property></product>
            <product><value>-0.072</value><property>aero/bi2vel</property><property>velocities/r-aero-rad_sec</property></product>
            <product><value>-0.0034</value><property>fcs/aileron-asym-rad</property></product>
          </sum>
        </product>
      </function>
    </axis>
  </aerodynamics>
</fdm_config>
