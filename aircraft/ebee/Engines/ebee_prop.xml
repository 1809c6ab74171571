<?xml version="1.0"?>
<!--
  7x5 in folding pusher propeller of an eBee-class flying wing (cosim model).

  The coefficient tables are our own smooth fit of the shape typical of thin
  electric props of pitch/diameter ~0.7 (static CT ~0.095, CP ~0.048, zero
  thrust near J = 0.8, peak efficiency ~0.71 at J ~0.55), not measured data.
  J = V / (n D), CT = T / (rho n^2 D^4), CP = P / (rho n^3 D^5).
  Ixx: blades (~10 g, (1/12) m D^2 = 2.6e-5) plus the outrunner's rotor (~1.4e-5).
-->
<propeller name="ebee_prop">
  <ixx unit="KG*M2"> 4.0e-05 </ixx>
  <diameter unit="IN"> 7.0 </diameter>
  <numblades> 2 </numblades>
  <constspeed> 0 </constspeed>

  <table name="C_THRUST" type="internal">
    <tableData>
        0.00    0.0950
        0.05    0.0939
        0.10    0.0916
        0.15    0.0885
        0.20    0.0847
        0.25    0.0802
        0.30    0.0752
        0.35    0.0697
        0.40    0.0637
        0.45    0.0572
        0.50    0.0502
        0.55    0.0428
        0.60    0.0350
        0.65    0.0269
        0.70    0.0183
        0.75    0.0093
        0.80    0.0000
        0.85   -0.0040
        0.90   -0.0080
        0.95   -0.0120
        1.00   -0.0160
        2.00   -0.0560
    </tableData>
  </table>

  <table name="C_POWER" type="internal">
    <tableData>
        0.00    0.0480
        0.05    0.0479
        0.10    0.0475
        0.15    0.0469
        0.20    0.0460
        0.25    0.0449
        0.30    0.0436
        0.35    0.0420
        0.40    0.0401
        0.45    0.0380
        0.50    0.0357
        0.55    0.0331
        0.60    0.0302
        0.65    0.0271
        0.70    0.0238
        0.75    0.0202
        0.80    0.0164
        0.85    0.0123
        0.90    0.0080
        0.95    0.0050
        1.00    0.0020
        2.00   -0.0400
    </tableData>
  </table>
</propeller>
