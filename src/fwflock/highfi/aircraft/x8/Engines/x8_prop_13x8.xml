<?xml version="1.0"?>
<!--
  File:    x8_prop_13x8.xml
  Model:   Fixed-pitch 2-blade 13x8 inch pusher propeller for the Skywalker X8.

  Coefficients use JSBSim's definitions (J = V/(n D), CT = T/(rho n^2 D^4),
  CP = P/(rho n^3 D^5)).  The table is a smooth hand-built fit shaped after
  published static/advance-ratio data of thin-electric APC-type props with
  pitch/diameter ~0.6: static CT ~0.105, CP ~0.052, peak efficiency ~0.75
  near J = 0.6, zero thrust near J = 0.85, windmilling (CP < 0) above J ~0.95.
  Not a measured data set.
  ixx: the physical value (13" blade pair ~25 g plus outrunner rotor) is about
  3e-4 kg m^2.  JSBSim integrates the shaft speed with explicit Euler, and its
  trim routine (FGPropulsion::GetSteadyState) does so with a 0.5 s step, which
  diverges for ixx below ~6e-4 kg m^2 with this prop/motor.  1.0e-3 kg m^2 is
  used: trim converges robustly, and the in-flight thrust response time
  constant (~I w^2 / 3P) is ~1 s at cruise, ~0.3 s at full throttle.
-->
<propeller name="x8_prop_13x8" version="1.1">
  <ixx unit="KG*M2"> 1.0e-03 </ixx>
  <diameter unit="IN"> 13.0 </diameter>
  <numblades> 2 </numblades>
  <gearratio> 1.0 </gearratio>
  <constspeed> 0 </constspeed>

  <table name="C_THRUST" type="internal">
    <tableData>
      0.00   0.1050
      0.10   0.1010
      0.20   0.0950
      0.30   0.0860
      0.40   0.0750
      0.50   0.0620
      0.60   0.0470
      0.70   0.0300
      0.80   0.0110
      0.85   0.0000
      0.90  -0.0110
      1.00  -0.0340
      1.20  -0.0800
      1.40  -0.1200
    </tableData>
  </table>

  <table name="C_POWER" type="internal">
    <tableData>
      0.00   0.0520
      0.10   0.0515
      0.20   0.0505
      0.30   0.0490
      0.40   0.0465
      0.50   0.0430
      0.60   0.0375
      0.70   0.0300
      0.80   0.0195
      0.85   0.0130
      0.90   0.0060
      1.00  -0.0100
      1.20  -0.0500
      1.40  -0.1000
    </tableData>
  </table>
</propeller>
