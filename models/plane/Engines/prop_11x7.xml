<?xml version="1.0"?>
<!-- Fixed-pitch 11 x 7 in two-blade electric propeller.
     C_THRUST(J) and C_POWER(J) are the quadratic fits of Beard & McLain, "Small Unmanned Aircraft"
     (2nd ed. supplement, uavbook aerosonde_parameters: C_T = 0.09357 - 0.06044 J - 0.1079 J^2,
     C_Q = 0.005230 + 0.004970 J - 0.01664 J^2, C_P = 2 pi C_Q), fitted to an APC thin-electric prop of
     pitch/diameter 0.65; applied here to an 11 x 7 (P/D 0.64) of the same family. Tabulated every 0.05 in
     advance ratio J = V / (n D); JSBSim clamps the tables beyond J = 1. -->
<propeller name="prop_11x7">
  <ixx unit="KG*M2"> 1.2e-4 </ixx>   <!-- assumed: 15 g blade (m L^2 / 12) plus the motor bell -->
  <diameter unit="M"> 0.2794 </diameter>
  <numblades> 2 </numblades>
  <gearratio> 1.0 </gearratio>
  <table name="C_THRUST" type="internal">
    <tableData>
         0.00   0.09357
         0.05   0.09028
         0.10   0.08645
         0.15   0.08208
         0.20   0.07717
         0.25   0.07172
         0.30   0.06573
         0.35   0.05920
         0.40   0.05213
         0.45   0.04452
         0.50   0.03638
         0.55   0.02769
         0.60   0.01846
         0.65   0.00870
         0.70  -0.00161
         0.75  -0.01245
         0.80  -0.02384
         0.85  -0.03576
         0.90  -0.04823
         0.95  -0.06123
         1.00  -0.07477
    </tableData>
  </table>
  <table name="C_POWER" type="internal">
    <tableData>
         0.00   0.03286
         0.05   0.03416
         0.10   0.03494
         0.15   0.03519
         0.20   0.03492
         0.25   0.03413
         0.30   0.03282
         0.35   0.03098
         0.40   0.02862
         0.45   0.02574
         0.50   0.02234
         0.55   0.01841
         0.60   0.01396
         0.65   0.00899
         0.70   0.00349
         0.75  -0.00253
         0.80  -0.00907
         0.85  -0.01613
         0.90  -0.02372
         0.95  -0.03183
         1.00  -0.04046
    </tableData>
  </table>
</propeller>
