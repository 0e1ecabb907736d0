<?xml version="1.0"?>
<!--
  File:    x8_motor.xml
  Model:   Brushless outrunner for the Skywalker X8 (fwflock high-fidelity sim).

  JSBSim <electric_engine> delivers shaft power = power * throttle-pos-norm to
  its thruster (here a fixed-pitch propeller, x8_prop_13x8.xml).  The rating is
  chosen, not measured: typical X8 builds use a ~600-1000 W outrunner on a
  4S LiPo pusher setup; 600 W gives about 27 N (~0.8 x weight) static thrust with
  the 13x8 propeller and leaves cruise (12-18 m/s) at 10-25 % throttle.
  No battery/voltage sag or motor efficiency map is modelled.
-->
<electric_engine name="x8_motor">
  <power unit="WATTS"> 600.0 </power>
</electric_engine>
