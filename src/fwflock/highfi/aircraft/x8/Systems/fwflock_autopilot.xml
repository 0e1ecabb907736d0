<?xml version="1.0"?>
<!--
  fwflock autopilot for the X8: roll-angle hold (elevon roll channel), airspeed hold (throttle) and
  altitude hold (pitch-angle loop on the elevon pitch channel). It runs at every JSBSim step.
  Setpoints (written by fwflock.highfi.uav.X8): ap/roll-setpoint-rad, ap/airspeed-setpoint-fps,
  ap/altitude-setpoint-ft. ap/enabled = 0 leaves the commands alone (for trim); ap/integrator-trigger
  = -1 resets the integrators, 0 lets them run. Gains are properties (ap/gain/...), ours, tuned on
  the step responses that fwflock's tests check.
-->
<system name="fwflock-autopilot">
  <property value="0">ap/enabled</property>
  <property value="-1">ap/integrator-trigger</property>
  <property value="0">ap/roll-setpoint-rad</property>
  <property value="49.2">ap/airspeed-setpoint-fps</property>
  <property value="328">ap/altitude-setpoint-ft</property>
  <property value="0">ap/elevator-trim</property>
  <property value="0.5">ap/throttle-trim</property>

  <property value="1.2">ap/gain/roll-kp</property>
  <property value="0.2">ap/gain/roll-ki</property>
  <property value="0.15">ap/gain/roll-rate-kd</property>
  <property value="0.02">ap/gain/alt-kp</property>
  <property value="0.0005">ap/gain/alt-ki</property>
  <property value="0.1">ap/gain/climb-kd</property>
  <property value="1.5">ap/gain/pitch-kp</property>
  <property value="0.3">ap/gain/pitch-ki</property>
  <property value="0.2">ap/gain/pitch-rate-kd</property>
  <property value="0.04">ap/gain/speed-kp</property>
  <property value="0.006">ap/gain/speed-ki</property>
  <property value="1">ap/gain/roll-sign</property>
  <property value="-1">ap/gain/pitch-sign</property>

  <channel name="roll hold">
    <summer name="ap/roll-error-rad">
      <input>ap/roll-setpoint-rad</input>
      <input>-attitude/phi-rad</input>
    </summer>
    <pid name="ap/roll-pi">
      <input>ap/roll-error-rad</input>
      <kp>ap/gain/roll-kp</kp>
      <ki>ap/gain/roll-ki</ki>
      <kd>0</kd>
      <trigger>ap/integrator-trigger</trigger>
    </pid>
    <fcs_function name="ap/roll-damping">
      <function>
        <product>
          <value>-1</value>
          <property>ap/gain/roll-rate-kd</property>
          <property>velocities/p-rad_sec</property>
        </product>
      </function>
    </fcs_function>
    <fcs_function name="ap/aileron-raw">
      <function>
        <product>
          <property>ap/gain/roll-sign</property>
          <sum>
            <property>ap/roll-pi</property>
            <property>ap/roll-damping</property>
          </sum>
        </product>
      </function>
      <clipto><min>-1</min><max>1</max></clipto>
    </fcs_function>
    <switch name="ap/aileron-out">
      <default value="fcs/aileron-cmd-norm"/>
      <test value="ap/aileron-raw">
        ap/enabled GT 0.5
      </test>
      <output>fcs/aileron-cmd-norm</output>
    </switch>
  </channel>

  <channel name="altitude hold">
    <summer name="ap/altitude-error-ft">
      <input>ap/altitude-setpoint-ft</input>
      <input>-position/h-sl-ft</input>
    </summer>
    <pid name="ap/altitude-pi">
      <input>ap/altitude-error-ft</input>
      <kp>ap/gain/alt-kp</kp>
      <ki>ap/gain/alt-ki</ki>
      <kd>0</kd>
      <trigger>ap/integrator-trigger</trigger>
    </pid>
    <fcs_function name="ap/pitch-setpoint-rad">
      <function>
        <difference>
          <property>ap/altitude-pi</property>
          <product>
            <property>ap/gain/climb-kd</property>
            <property>velocities/h-dot-fps</property>
          </product>
        </difference>
      </function>
      <clipto><min>-0.26</min><max>0.26</max></clipto>
    </fcs_function>
    <summer name="ap/pitch-error-rad">
      <input>ap/pitch-setpoint-rad</input>
      <input>-attitude/theta-rad</input>
    </summer>
    <pid name="ap/pitch-pi">
      <input>ap/pitch-error-rad</input>
      <kp>ap/gain/pitch-kp</kp>
      <ki>ap/gain/pitch-ki</ki>
      <kd>0</kd>
      <trigger>ap/integrator-trigger</trigger>
    </pid>
    <fcs_function name="ap/elevator-raw">
      <function>
        <sum>
          <property>ap/elevator-trim</property>
          <product>
            <property>ap/gain/pitch-sign</property>
            <difference>
              <property>ap/pitch-pi</property>
              <product>
                <property>ap/gain/pitch-rate-kd</property>
                <property>velocities/q-rad_sec</property>
              </product>
            </difference>
          </product>
        </sum>
      </function>
      <clipto><min>-1</min><max>1</max></clipto>
    </fcs_function>
    <switch name="ap/elevator-out">
      <default value="fcs/elevator-cmd-norm"/>
      <test value="ap/elevator-raw">
        ap/enabled GT 0.5
      </test>
      <output>fcs/elevator-cmd-norm</output>
    </switch>
  </channel>

  <channel name="airspeed hold">
    <summer name="ap/airspeed-error-fps">
      <input>ap/airspeed-setpoint-fps</input>
      <input>-velocities/vt-fps</input>
    </summer>
    <!-- Anti-windup: hold the integrator while the throttle is saturated (last step's value). -->
    <switch name="ap/airspeed-trigger">
      <default value="ap/integrator-trigger"/>
      <test logic="OR" value="1">
        ap/throttle-unclipped LT 0
        ap/throttle-unclipped GT 1
      </test>
    </switch>
    <pid name="ap/airspeed-pi">
      <input>ap/airspeed-error-fps</input>
      <kp>ap/gain/speed-kp</kp>
      <ki>ap/gain/speed-ki</ki>
      <kd>0</kd>
      <trigger>ap/airspeed-trigger</trigger>
    </pid>
    <summer name="ap/throttle-unclipped">
      <input>ap/throttle-trim</input>
      <input>ap/airspeed-pi</input>
    </summer>
    <summer name="ap/throttle-raw">
      <input>ap/throttle-unclipped</input>
      <clipto><min>0</min><max>1</max></clipto>
    </summer>
    <switch name="ap/throttle-out">
      <default value="fcs/throttle-cmd-norm"/>
      <test value="ap/throttle-raw">
        ap/enabled GT 0.5
      </test>
      <output>fcs/throttle-cmd-norm</output>
    </switch>
  </channel>
</system>
