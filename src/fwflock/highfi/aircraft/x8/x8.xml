<?xml version="1.0"?>
<!--
  Skywalker X8 flying wing - JSBSim FDM for fwflock (high-fidelity backend).

  Aerodynamics: linear 6-DOF coefficient model of
    K. Gryte, R. Hann, M. Alam, J. Rohac, T. A. Johansen, T. I. Fossen,
    "Aerodynamic modeling of the Skywalker X8 Fixed-Wing Unmanned Aerial
    Vehicle", ICUAS 2018, Dallas (https://folk.ntnu.no/torarnj/icuasX8.pdf),
  using the parameter set the authors published with it (x8_param.mat in the
  github repository krisgry/x8).  The numbers below were cross-checked against
  two independent transcriptions of that file (FW-JSBGym "AeroModel" and an
  "X8Parameters" Python port) and the krisgry/x8 README, which documents the
  author's adjustments of the raw paper values:
    * C_m_0 = 0.0227, C_m_alpha = -0.4629, C_m_delta_e = -0.2292 (moved from
      the XFLR/wind-tunnel fit to match flight experience, see the paper),
    * C_n_r = -0.072 (6x the XFLR5 value, winglet effect under-predicted),
    * C_l_0 = C_n_0 = C_Y_0 = 0 (symmetry; tunnel offsets were mounting errors).
  Force/moment equations follow krisgry/x8 forces.m (Beard & McLain form):
    CL = CL0 + CLa a + CLq c/(2V) q + CLde de
    CD = CD0 + CDa1 a + CDa2 a^2 + CDb2 b^2 + CDq c/(2V) q + CDde de^2
    CY = CYb b + CYp b/(2V) p + CYr b/(2V) r + CYda da
    Cl = Clb b + Clp b/(2V) p + Clr b/(2V) r + Clda da        (x span)
    Cm = Cm0 + Cma a + Cmq c/(2V) q + Cmde de                   (x chord)
    Cn = Cnb b + Cnp b/(2V) p + Cnr b/(2V) r + Cnda da          (x span)
  with a, b, de, da in radians.  No stall model: valid for roughly
  -5 deg < alpha < 12 deg; the linear lift keeps growing beyond that.
  Deliberately omitted: C_D_beta1 = -0.0058 (odd in beta, i.e. an asymmetry
  of the tunnel set-up like C_l_0/C_n_0), so drag is symmetric in sideslip.

  Sign conventions (standard JSBSim / aerospace):
    fcs/elevator-cmd-norm > 0  -> both elevons trailing-edge down -> nose down
    fcs/aileron-cmd-norm  > 0  -> left elevon down, right elevon up -> roll right
    de = (dL + dR)/2, da = (dL - dR)/2, each elevon limited to +/-30 deg.

  Structural frame (JSBSim): x aft, y right, z up; origin at the CG, which is
  also the aerodynamic reference point (the published moments are about the CG).

  Interface: commands fcs/elevator-cmd-norm, fcs/aileron-cmd-norm (-1..1),
  fcs/throttle-cmd-norm (0..1).  JSBSim's trim (simulation/do_simple_trim 0/1)
  leaves its elevator solution in fcs/pitch-trim-cmd-norm (summed with
  fcs/elevator-cmd-norm below) and its throttle in fcs/throttle-cmd-norm.
  Effector outputs: fcs/left-elevon-pos-rad, fcs/right-elevon-pos-rad,
  fcs/elevator-pos-rad, fcs/aileron-pos-rad, fcs/throttle-pos-norm.
-->
<fdm_config name="Skywalker X8" version="2.0" release="BETA"
            xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
            xsi:noNamespaceSchemaLocation="http://jsbsim.sourceforge.net/JSBSim.xsd">

  <fileheader>
    <author> fwflock </author>
    <filecreationdate> 2025-01-01 </filecreationdate>
    <version> 1.0 </version>
    <description> Skywalker X8 flying-wing UAV (elevons, electric pusher) </description>
    <reference refID="Gryte2018"
               author="K. Gryte, R. Hann, M. Alam, J. Rohac, T. A. Johansen, T. I. Fossen"
               title="Aerodynamic modeling of the Skywalker X8 Fixed-Wing Unmanned Aerial Vehicle"
               date="2018"/>
  </fileheader>

  <!-- Geometry: Gryte 2018 / x8_param.mat: S = 0.75 m2, b = 2.1 m, c = 0.3571 m -->
  <metrics>
    <wingarea unit="M2"> 0.75 </wingarea>
    <wingspan unit="M"> 2.10 </wingspan>
    <chord unit="M"> 0.3571 </chord>
    <htailarea unit="M2"> 0.0 </htailarea>
    <htailarm unit="M"> 0.0 </htailarm>
    <vtailarea unit="M2"> 0.0 </vtailarea>
    <vtailarm unit="M"> 0.0 </vtailarm>
    <location name="AERORP" unit="M">
      <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z>
    </location>
    <location name="EYEPOINT" unit="M">
      <x> -0.30 </x> <y> 0.0 </y> <z> 0.05 </z>
    </location>
    <location name="VRP" unit="M">
      <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z>
    </location>
  </metrics>

  <!--
    Mass 3.364 kg (Gryte 2018 / x8_param.mat).
    Inertia: x8_param.mat lists Jx = 1.229, Jy = 0.1702, Jz = 0.8808,
    Jxz = 0.9343 kg m2, which its authors call "very rough initial tests"; that
    set violates the triangle inequality (Jy + Jz < Jx), i.e. it is not a
    physically possible rigid body.  We therefore use the later NTNU estimate
    found in the "fcat" X8 icing toolbox (SkywalkerX8Constants):
    Ixx = 0.340, Iyy = 0.165, Izz = 0.400 kg m2, tensor term I_xz = -0.031,
    i.e. product of inertia Jxz = +0.031 kg m2 in the Beard & McLain sense,
    which is JSBSim's default sign for <ixz> (tensor entry = -ixz).
  -->
  <mass_balance>
    <ixx unit="KG*M2"> 0.340 </ixx>
    <iyy unit="KG*M2"> 0.165 </iyy>
    <izz unit="KG*M2"> 0.400 </izz>
    <ixy unit="KG*M2"> 0.0 </ixy>
    <ixz unit="KG*M2"> 0.031 </ixz>
    <iyz unit="KG*M2"> 0.0 </iyz>
    <emptywt unit="KG"> 3.364 </emptywt>
    <location name="CG" unit="M">
      <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z>
    </location>
  </mass_balance>

  <!-- Belly skid + two rear skids + wing-tip bumpers (X8 lands on its belly). -->
  <ground_reactions>
    <contact type="STRUCTURE" name="NOSE_SKID">
      <location unit="M"> <x> -0.35 </x> <y> 0.0 </y> <z> -0.10 </z> </location>
      <static_friction> 0.6 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 1500.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 60.0 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="LEFT_SKID">
      <location unit="M"> <x> 0.20 </x> <y> -0.30 </y> <z> -0.10 </z> </location>
      <static_friction> 0.6 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 1500.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 60.0 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="RIGHT_SKID">
      <location unit="M"> <x> 0.20 </x> <y> 0.30 </y> <z> -0.10 </z> </location>
      <static_friction> 0.6 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 1500.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 60.0 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="LEFT_WINGTIP">
      <location unit="M"> <x> 0.35 </x> <y> -1.05 </y> <z> 0.0 </z> </location>
      <static_friction> 0.6 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 1500.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 60.0 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="RIGHT_WINGTIP">
      <location unit="M"> <x> 0.35 </x> <y> 1.05 </y> <z> 0.0 </z> </location>
      <static_friction> 0.6 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <spring_coeff unit="N/M"> 1500.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 60.0 </damping_coeff>
    </contact>
  </ground_reactions>

  <!-- Electric pusher on the centre line, thrust line through the CG. -->
  <propulsion>
    <engine file="x8_motor">
      <thruster file="x8_prop_13x8">
        <location unit="M"> <x> 0.30 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
        <orient unit="DEG"> <roll> 0.0 </roll> <pitch> 0.0 </pitch> <yaw> 0.0 </yaw> </orient>
        <sense> 1 </sense> <!-- see "propeller-sense" in the FCS: reaction torque/gyro off -->
        <p_factor> 0.0 </p_factor>
      </thruster>
    </engine>
  </propulsion>

  <!-- fwflock autopilot (Systems/fwflock_autopilot.xml, maintained with fwflock.highfi.uav);
       it runs before the FCS below and, with ap/enabled = 0, leaves the fcs/*-cmd-norm alone. -->
  <system file="fwflock_autopilot"/>

  <flight_control name="X8 elevon FCS">

    <channel name="Pitch">
      <summer name="fcs/pitch-trim-sum">
        <input>fcs/elevator-cmd-norm</input>
        <input>fcs/pitch-trim-cmd-norm</input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </summer>
      <!-- +/-1 maps to +/-30 deg of symmetric elevon deflection -->
      <pure_gain name="fcs/elevator-req-rad">
        <input>fcs/pitch-trim-sum</input>
        <gain> 0.5235988 </gain>
      </pure_gain>
    </channel>

    <channel name="Roll">
      <summer name="fcs/roll-trim-sum">
        <input>fcs/aileron-cmd-norm</input>
        <input>fcs/roll-trim-cmd-norm</input>
        <clipto> <min> -1 </min> <max> 1 </max> </clipto>
      </summer>
      <!-- +/-1 maps to +/-30 deg of differential elevon deflection -->
      <pure_gain name="fcs/aileron-req-rad">
        <input>fcs/roll-trim-sum</input>
        <gain> 0.5235988 </gain>
      </pure_gain>
    </channel>

    <channel name="Elevon mixer">
      <summer name="fcs/left-elevon-mix">
        <input>fcs/elevator-req-rad</input>
        <input>fcs/aileron-req-rad</input>
        <clipto> <min> -0.5235988 </min> <max> 0.5235988 </max> </clipto>
        <output>fcs/left-elevon-pos-rad</output>
      </summer>
      <summer name="fcs/right-elevon-mix">
        <input>fcs/elevator-req-rad</input>
        <input>-fcs/aileron-req-rad</input>
        <clipto> <min> -0.5235988 </min> <max> 0.5235988 </max> </clipto>
        <output>fcs/right-elevon-pos-rad</output>
      </summer>
      <!-- equivalent elevator / aileron of the (clipped) elevon pair -->
      <fcs_function name="fcs/elevator-equiv">
        <function>
          <product>
            <value> 0.5 </value>
            <sum>
              <property>fcs/left-elevon-pos-rad</property>
              <property>fcs/right-elevon-pos-rad</property>
            </sum>
          </product>
        </function>
        <output>fcs/elevator-pos-rad</output>
      </fcs_function>
      <fcs_function name="fcs/aileron-equiv">
        <function>
          <product>
            <value> 0.5 </value>
            <difference>
              <property>fcs/left-elevon-pos-rad</property>
              <property>fcs/right-elevon-pos-rad</property>
            </difference>
          </product>
        </function>
        <output>fcs/aileron-pos-rad</output>
      </fcs_function>
      <pure_gain name="fcs/elevator-pos-norm-calc">
        <input>fcs/elevator-pos-rad</input>
        <gain> 1.9098593 </gain>
        <output>fcs/elevator-pos-norm</output>
      </pure_gain>
    </channel>

    <!--
      Throttle.  JSBSim's <electric_engine> delivers power = rating x throttle
      at any shaft speed, and FGPropeller turns that into torque P/omega (with
      omega floored at 1 rad/s near standstill), so a throttle step with the
      prop stopped gives an unphysical one-step spin-up/thrust spike.  A real
      brushless motor is current (torque) limited at low speed, so the power
      reaching the engine is capped at Q_max * omega, Q_max = 0.8 N m
      (~50 A on a Kv 600-700 motor).  The cap only acts below ~7000 rpm at
      full throttle; in trimmed cruise (3500-5000 rpm, <25 % throttle) it is
      inactive, so fcs/throttle-pos-norm = fcs/throttle-cmd-norm there.
    -->
    <channel name="Throttle">
      <fcs_function name="fcs/motor-power-limit-norm">
        <function>
          <description>Q_max * omega / P_rated (omega below 0.01 rad/s counts as 1 rad/s, as in FGPropeller)</description>
          <quotient>
            <product>
              <value> 0.8 </value>
              <ifthen>
                <lt>
                  <property>propulsion/engine/propeller-rpm</property>
                  <value> 0.0955 </value>
                </lt>
                <value> 1.0 </value>
                <product>
                  <property>propulsion/engine/propeller-rpm</property>
                  <value> 0.10471976 </value>
                </product>
              </ifthen>
            </product>
            <value> 600.0 </value>
          </quotient>
        </function>
      </fcs_function>
      <fcs_function name="fcs/throttle-limited">
        <function>
          <min>
            <max>
              <property>fcs/throttle-cmd-norm</property>
              <value> 0.0 </value>
            </max>
            <value> 1.0 </value>
            <property>fcs/motor-power-limit-norm</property>
          </min>
        </function>
        <output>fcs/throttle-pos-norm</output>
      </fcs_function>
      <!--
        Propeller reaction torque and gyroscopic moment are switched off
        (propeller "sense" forced to 0; the XML <sense> only accepts +/-1).
        Reasons: (1) the X8 has no rudder, and with a motor torque the
        asymmetric roll trim needs a yaw control that does not exist, so
        JSBSim's full trim (do_simple_trim = 1) fails on rdot; (2) the shaft
        inertia above is inflated for numerical reasons, which would inflate
        the gyroscopic moment too.  The real effect is small: ~0.13 N m of
        roll torque in cruise vs. ~26 N m/rad of elevon roll authority.
      -->
      <pure_gain name="fcs/propeller-sense-override">
        <input>fcs/throttle-cmd-norm</input>
        <gain> 0.0 </gain>
        <output>propulsion/engine/propeller-sense</output>
      </pure_gain>
    </channel>

  </flight_control>

  <aerodynamics>

    <!-- Lift (wind axes).  Values: x8_param.mat (Gryte 2018). -->
    <axis name="LIFT">
      <function name="aero/force/CL0">
        <description>Lift at zero alpha, C_L_0 = 0.0867</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <value> 0.0867 </value>
        </product>
      </function>
      <function name="aero/force/CLalpha">
        <description>Lift due to alpha, C_L_alpha = 4.0203 /rad</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/alpha-rad</property>
          <value> 4.0203 </value>
        </product>
      </function>
      <function name="aero/force/CLq">
        <description>Lift due to pitch rate, C_L_q = 3.87</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/ci2vel</property>
          <property>velocities/q-aero-rad_sec</property>
          <value> 3.87 </value>
        </product>
      </function>
      <function name="aero/force/CLde">
        <description>Lift due to elevator, C_L_delta_e = 0.2781 /rad</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>fcs/elevator-pos-rad</property>
          <value> 0.2781 </value>
        </product>
      </function>
    </axis>

    <!-- Drag (wind axes).  Values: x8_param.mat (Gryte 2018). -->
    <axis name="DRAG">
      <function name="aero/force/CD0">
        <description>Drag at zero alpha, C_D_0 = 0.0197</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <value> 0.0197 </value>
        </product>
      </function>
      <function name="aero/force/CDalpha">
        <description>Linear drag due to alpha, C_D_alpha1 = 0.0791 /rad</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/alpha-rad</property>
          <value> 0.0791 </value>
        </product>
      </function>
      <function name="aero/force/CDalpha2">
        <description>Quadratic drag due to alpha, C_D_alpha2 = 1.0555 /rad^2</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/alpha-rad</property>
          <property>aero/alpha-rad</property>
          <value> 1.0555 </value>
        </product>
      </function>
      <function name="aero/force/CDbeta2">
        <description>Quadratic drag due to sideslip, C_D_beta2 = 0.1478 /rad^2</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/beta-rad</property>
          <property>aero/beta-rad</property>
          <value> 0.1478 </value>
        </product>
      </function>
      <function name="aero/force/CDq">
        <description>Drag due to pitch rate, C_D_q = 0 (published value)</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/ci2vel</property>
          <property>velocities/q-aero-rad_sec</property>
          <value> 0.0 </value>
        </product>
      </function>
      <function name="aero/force/CDde">
        <description>Drag due to elevator, C_D_delta_e = 0.0633 /rad^2 (times de^2, as in forces.m)</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>fcs/elevator-pos-rad</property>
          <property>fcs/elevator-pos-rad</property>
          <value> 0.0633 </value>
        </product>
      </function>
    </axis>

    <!-- Side force (wind axes, positive right).  Values: x8_param.mat. -->
    <axis name="SIDE">
      <function name="aero/force/CYbeta">
        <description>Side force due to beta, C_Y_beta = -0.2239 /rad</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/beta-rad</property>
          <value> -0.2239 </value>
        </product>
      </function>
      <function name="aero/force/CYp">
        <description>Side force due to roll rate, C_Y_p = -0.1374</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/bi2vel</property>
          <property>velocities/p-aero-rad_sec</property>
          <value> -0.1374 </value>
        </product>
      </function>
      <function name="aero/force/CYr">
        <description>Side force due to yaw rate, C_Y_r = 0.0839</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>aero/bi2vel</property>
          <property>velocities/r-aero-rad_sec</property>
          <value> 0.0839 </value>
        </product>
      </function>
      <function name="aero/force/CYda">
        <description>Side force due to aileron, C_Y_delta_a = 0.0433 /rad</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>fcs/aileron-pos-rad</property>
          <value> 0.0433 </value>
        </product>
      </function>
    </axis>

    <!-- Rolling moment (body axes).  Values: x8_param.mat. -->
    <axis name="ROLL">
      <function name="aero/moment/Clbeta">
        <description>Roll due to beta, C_l_beta = -0.0849 /rad</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>aero/beta-rad</property>
          <value> -0.0849 </value>
        </product>
      </function>
      <function name="aero/moment/Clp">
        <description>Roll damping, C_l_p = -0.4042</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property>
          <property>velocities/p-aero-rad_sec</property>
          <value> -0.4042 </value>
        </product>
      </function>
      <function name="aero/moment/Clr">
        <description>Roll due to yaw rate, C_l_r = 0.0555</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property>
          <property>velocities/r-aero-rad_sec</property>
          <value> 0.0555 </value>
        </product>
      </function>
      <function name="aero/moment/Clda">
        <description>Roll due to aileron, C_l_delta_a = 0.1202 /rad</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>fcs/aileron-pos-rad</property>
          <value> 0.1202 </value>
        </product>
      </function>
    </axis>

    <!-- Pitching moment (body axes).  Values: x8_param.mat / krisgry README. -->
    <axis name="PITCH">
      <function name="aero/moment/Cm0">
        <description>Pitch moment at zero alpha, C_m_0 = 0.0227</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/cbarw-ft</property>
          <value> 0.0227 </value>
        </product>
      </function>
      <function name="aero/moment/Cmalpha">
        <description>Pitch moment due to alpha, C_m_alpha = -0.4629 /rad</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/cbarw-ft</property>
          <property>aero/alpha-rad</property>
          <value> -0.4629 </value>
        </product>
      </function>
      <function name="aero/moment/Cmq">
        <description>Pitch damping, C_m_q = -1.3012</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/cbarw-ft</property>
          <property>aero/ci2vel</property>
          <property>velocities/q-aero-rad_sec</property>
          <value> -1.3012 </value>
        </product>
      </function>
      <function name="aero/moment/Cmde">
        <description>Pitch moment due to elevator, C_m_delta_e = -0.2292 /rad</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/cbarw-ft</property>
          <property>fcs/elevator-pos-rad</property>
          <value> -0.2292 </value>
        </product>
      </function>
    </axis>

    <!-- Yawing moment (body axes).  Values: x8_param.mat. -->
    <axis name="YAW">
      <function name="aero/moment/Cnbeta">
        <description>Weathercock stability, C_n_beta = 0.0283 /rad</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>aero/beta-rad</property>
          <value> 0.0283 </value>
        </product>
      </function>
      <function name="aero/moment/Cnp">
        <description>Yaw due to roll rate, C_n_p = 0.0044</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property>
          <property>velocities/p-aero-rad_sec</property>
          <value> 0.0044 </value>
        </product>
      </function>
      <function name="aero/moment/Cnr">
        <description>Yaw damping, C_n_r = -0.072 (6x XFLR5 value, per krisgry/x8)</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>aero/bi2vel</property>
          <property>velocities/r-aero-rad_sec</property>
          <value> -0.072 </value>
        </product>
      </function>
      <function name="aero/moment/Cnda">
        <description>Adverse yaw due to aileron, C_n_delta_a = -0.00339 /rad</description>
        <product>
          <property>aero/qbar-psf</property>
          <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property>
          <property>fcs/aileron-pos-rad</property>
          <value> -0.00339 </value>
        </product>
      </function>
    </axis>

  </aerodynamics>

</fdm_config>
