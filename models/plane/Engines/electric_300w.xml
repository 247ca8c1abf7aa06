<?xml version="1.0"?>
<!-- Brushless outrunner + ESC of a 2.5 kg electric UAV, seen by JSBSim as a pure shaft-power source
     (FGElectric: shaft power = throttle-pos-norm x power). sitl/plane_jsbsim.py sets throttle-pos-norm
     from the throttle command, the supply voltage and an ESC torque limit; see models/plane/README.md. -->
<electric_engine name="electric_300w">
  <power unit="WATTS"> 300.0 </power>  <!-- assumed: 300 W shaft, a "3536"-class outrunner on 4S -->
</electric_engine>
