<?xml version="1.0"?>
<!--
  flightstack "plane": a 2.5 kg, 2.0 m span electric tractor UAV with tricycle gear, written for the SITL
  (sitl/plane_jsbsim.py). Figures and their sources: models/plane/README.md.

  Structural frame (JSBSim): X aft from the nose, Y right, Z up, metres. The CG, the aerodynamic reference
  point and the propeller hub are on the fuselage axis (Z = 0), so thrust makes no pitching moment.

  Control surfaces use flightstack's convention, NOT JSBSim's usual one: a positive deflection makes a
  positive body moment (FRD): fcs/aileron-rad > 0 rolls right, fcs/elevator-rad > 0 pitches nose-up
  (trailing edge up), fcs/rudder-rad > 0 yaws nose-right (trailing edge right). Inputs are
  fcs/roll-cmd-norm, fcs/pitch-cmd-norm, fcs/yaw-cmd-norm in -1..1.
-->
<fdm_config name="plane" version="2.0" release="ALPHA">

  <fileheader>
    <author> flightstack </author>
    <description> Small electric fixed-wing UAV for the flightstack SITL </description>
    <note> Aerodynamics: aero_strip.xml, generated from the airframe's geometry by strip theory (python -m sitl.aero.generate_jsbsim) </note>
  </fileheader>

  <metrics>
    <wingarea unit="M2"> 0.40 </wingarea>
    <wingspan unit="M"> 2.00 </wingspan>
    <chord unit="M"> 0.20 </chord>
    <htailarea unit="M2"> 0.060 </htailarea>
    <htailarm unit="M"> 0.75 </htailarm>
    <vtailarea unit="M2"> 0.035 </vtailarea>
    <vtailarm unit="M"> 0.75 </vtailarm>
    <location name="AERORP" unit="M"> <x> 0.35 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
    <location name="EYEPOINT" unit="M"> <x> 0.35 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
    <location name="VRP" unit="M"> <x> 0.35 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
  </metrics>

  <mass_balance>
    <ixx unit="KG*M2"> 0.12 </ixx>
    <iyy unit="KG*M2"> 0.14 </iyy>
    <izz unit="KG*M2"> 0.25 </izz>
    <ixy unit="KG*M2"> 0.0 </ixy>
    <ixz unit="KG*M2"> 0.0 </ixz>
    <iyz unit="KG*M2"> 0.0 </iyz>
    <emptywt unit="KG"> 2.5 </emptywt>
    <location name="CG" unit="M"> <x> 0.35 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
  </mass_balance>

  <ground_reactions>
    <!-- Wheel contact points 0.16 m below the fuselage axis. Static loads: nose 4.6 N, each main 9.9 N. -->
    <contact type="BOGEY" name="NOSE">
      <location unit="M"> <x> 0.05 </x> <y> 0.0 </y> <z> -0.16 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.03 </rolling_friction>
      <spring_coeff unit="N/M"> 467.0 </spring_coeff>   <!-- same static compression (9.9 mm) as the mains: sits level -->
      <damping_coeff unit="N/M/SEC"> 15.0 </damping_coeff>
      <max_steer unit="DEG"> 20.0 </max_steer>
      <brake_group> NONE </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="LEFT_MAIN">
      <location unit="M"> <x> 0.42 </x> <y> -0.20 </y> <z> -0.16 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.03 </rolling_friction>
      <spring_coeff unit="N/M"> 1000.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 30.0 </damping_coeff>
      <max_steer unit="DEG"> 0.0 </max_steer>
      <brake_group> LEFT </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <contact type="BOGEY" name="RIGHT_MAIN">
      <location unit="M"> <x> 0.42 </x> <y> 0.20 </y> <z> -0.16 </z> </location>
      <static_friction> 0.8 </static_friction>
      <dynamic_friction> 0.5 </dynamic_friction>
      <rolling_friction> 0.03 </rolling_friction>
      <spring_coeff unit="N/M"> 1000.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 30.0 </damping_coeff>
      <max_steer unit="DEG"> 0.0 </max_steer>
      <brake_group> RIGHT </brake_group>
      <retractable> 0 </retractable>
    </contact>
    <!-- Tail skid (limits rotation to about 11.6 deg on the mains) and wing tips. -->
    <contact type="STRUCTURE" name="TAIL">
      <location unit="M"> <x> 1.15 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
      <static_friction> 0.5 </static_friction>
      <dynamic_friction> 0.4 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 60.0 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="LEFT_TIP">
      <location unit="M"> <x> 0.35 </x> <y> -1.0 </y> <z> 0.02 </z> </location>
      <static_friction> 0.5 </static_friction>
      <dynamic_friction> 0.4 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 60.0 </damping_coeff>
    </contact>
    <contact type="STRUCTURE" name="RIGHT_TIP">
      <location unit="M"> <x> 0.35 </x> <y> 1.0 </y> <z> 0.02 </z> </location>
      <static_friction> 0.5 </static_friction>
      <dynamic_friction> 0.4 </dynamic_friction>
      <spring_coeff unit="N/M"> 3000.0 </spring_coeff>
      <damping_coeff unit="N/M/SEC"> 60.0 </damping_coeff>
    </contact>
  </ground_reactions>

  <propulsion>
    <engine file="electric_300w">
      <thruster file="prop_11x7">
        <location unit="M"> <x> 0.0 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
        <orient unit="DEG"> <roll> 0.0 </roll> <pitch> 0.0 </pitch> <yaw> 0.0 </yaw> </orient>
        <sense> 1 </sense>   <!-- clockwise seen from behind -->
      </thruster>
    </engine>
  </propulsion>

  <system name="sitl-figures">
    <!-- Figures sitl/plane_jsbsim.py reads at load time (JSBSim itself does not use them); sources in
         README.md. -->
    <property value="0.5"> sitl/esc-torque-limit-nm </property>
    <property value="0.80"> sitl/motor-efficiency </property>
    <property value="3.0"> sitl/avionics-power-w </property>
    <property value="14.8"> sitl/motor-nominal-voltage-v </property>
    <property value="4"> sitl/battery-cells </property>
    <property value="4000.0"> sitl/battery-capacity-mah </property>
    <property value="0.05"> sitl/battery-internal-resistance-ohm </property>
  </system>

  <external_reactions>
    <!-- The thrower's hand (sitl/hand_launch.py): a force at the CG along a local-NED direction that
         sitl/plane_jsbsim.py sets every step; zero unless the plane is hand-launched. -->
    <force name="hand" frame="LOCAL">
      <location unit="M"> <x> 0.35 </x> <y> 0.0 </y> <z> 0.0 </z> </location>
      <direction> <x> 0.0 </x> <y> 0.0 </y> <z> -1.0 </z> </direction>
    </force>
  </external_reactions>

  <flight_control name="plane">
    <property value="0.0"> fcs/roll-cmd-norm </property>
    <property value="0.0"> fcs/pitch-cmd-norm </property>
    <property value="0.0"> fcs/yaw-cmd-norm </property>
    <!-- Normalised command -> deflection, then a hobby-servo model: first-order lag (25 ms) and a
         rate limit of 0.12 s per 60 deg. -->
    <channel name="Roll">
      <pure_gain name="fcs/aileron-cmd-rad">
        <input> fcs/roll-cmd-norm </input>
        <gain> 0.35 </gain>
        <clipto> <min> -0.35 </min> <max> 0.35 </max> </clipto>
      </pure_gain>
      <actuator name="fcs/aileron-actuator">
        <input> fcs/aileron-cmd-rad </input>
        <lag> 40.0 </lag>
        <rate_limit> 8.7 </rate_limit>
        <output> fcs/aileron-rad </output>
      </actuator>
    </channel>
    <channel name="Pitch">
      <pure_gain name="fcs/elevator-cmd-rad">
        <input> fcs/pitch-cmd-norm </input>
        <gain> 0.44 </gain>
        <clipto> <min> -0.44 </min> <max> 0.44 </max> </clipto>
      </pure_gain>
      <actuator name="fcs/elevator-actuator">
        <input> fcs/elevator-cmd-rad </input>
        <lag> 40.0 </lag>
        <rate_limit> 8.7 </rate_limit>
        <output> fcs/elevator-rad </output>
      </actuator>
    </channel>
    <channel name="Yaw">
      <pure_gain name="fcs/rudder-cmd-rad">
        <input> fcs/yaw-cmd-norm </input>
        <gain> 0.35 </gain>
        <clipto> <min> -0.35 </min> <max> 0.35 </max> </clipto>
      </pure_gain>
      <actuator name="fcs/rudder-actuator">
        <input> fcs/rudder-cmd-rad </input>
        <lag> 40.0 </lag>
        <rate_limit> 8.7 </rate_limit>
        <output> fcs/rudder-rad </output>
      </actuator>
    </channel>
  </flight_control>

  <!-- Generated from the wing, tail and fuselage geometry (sitl/aero/generate_jsbsim.py PlaneGeometry):
       change the geometry and regenerate, do not edit aero_strip.xml. -->
  <aerodynamics file="aero_strip"/>

</fdm_config>
