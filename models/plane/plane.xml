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
    <note> Nondimensional derivatives after Beard and McLain, Small Unmanned Aircraft (2012), Aerosonde set </note>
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

  <aerodynamics>
    <!-- Coefficient build-up in the style of Beard and McLain ch. 4 (stability derivatives per radian,
         rates normalised by b/2V or c/2V). Surface signs follow the convention in the header. -->

    <function name="aero/coefficient/CL-wing">
      <description> Lift of the wing-body against alpha: CL0 0.23, slope 5.15/rad, CLmax 1.10 at 10 deg,
        then a flat-plate-like post-stall curve. </description>
      <table>
        <independentVar lookup="row"> aero/alpha-rad </independentVar>
        <tableData>
          -3.1416   0.00
          -2.3562   0.90
          -1.5708   0.00
          -0.7854  -0.90
          -0.4363  -0.70
          -0.2618  -0.75
          -0.2094  -0.85
          -0.1396  -0.49
           0.0000   0.23
           0.1396   0.95
           0.1745   1.10
           0.2094   1.05
           0.2618   0.90
           0.3491   0.80
           0.4363   0.75
           0.7854   0.90
           1.5708   0.00
           2.3562  -0.90
           3.1416   0.00
        </tableData>
      </table>
    </function>

    <axis name="LIFT">
      <function name="aero/force/lift-alpha">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> aero/coefficient/CL-wing </property>
        </product>
      </function>
      <function name="aero/force/lift-q">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> aero/ci2vel </property> <property> velocities/q-aero-rad_sec </property>
          <value> 7.95 </value>
        </product>
      </function>
      <function name="aero/force/lift-elevator">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> fcs/elevator-rad </property>
          <value> -0.13 </value>
        </product>
      </function>
    </axis>

    <axis name="DRAG">
      <function name="aero/force/drag-parasite">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <value> 0.030 </value>
        </product>
      </function>
      <function name="aero/force/drag-induced">
        <description> CL^2 / (pi e AR), e = 0.9, AR = 10 </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> aero/coefficient/CL-wing </property> <property> aero/coefficient/CL-wing </property>
          <value> 0.03537 </value>
        </product>
      </function>
      <function name="aero/force/drag-stall">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <table>
            <independentVar lookup="row"> aero/alpha-rad </independentVar>
            <tableData>
              -3.1416   0.05
              -2.3562   0.85
              -1.5708   1.20
              -0.7854   0.85
              -0.5236   0.50
              -0.3491   0.25
              -0.2618   0.10
              -0.2094   0.03
              -0.1745   0.00
               0.1745   0.00
               0.2094   0.03
               0.2618   0.10
               0.3491   0.25
               0.5236   0.50
               0.7854   0.85
               1.5708   1.20
               2.3562   0.85
               3.1416   0.05
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/force/drag-beta">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> aero/beta-rad </property> <property> aero/beta-rad </property>
          <value> 0.10 </value>
        </product>
      </function>
    </axis>

    <axis name="SIDE">
      <function name="aero/force/side-beta">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> aero/beta-rad </property>
          <value> -0.98 </value>
        </product>
      </function>
      <function name="aero/force/side-aileron">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> fcs/aileron-rad </property>
          <value> 0.075 </value>
        </product>
      </function>
      <function name="aero/force/side-rudder">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> fcs/rudder-rad </property>
          <value> -0.19 </value>
        </product>
      </function>
    </axis>

    <axis name="ROLL">
      <function name="aero/moment/roll-beta">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property> <property> aero/beta-rad </property>
          <value> -0.13 </value>
        </product>
      </function>
      <function name="aero/moment/roll-p">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property> <property> aero/bi2vel </property>
          <property> velocities/p-aero-rad_sec </property>
          <value> -0.51 </value>
        </product>
      </function>
      <function name="aero/moment/roll-r">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property> <property> aero/bi2vel </property>
          <property> velocities/r-aero-rad_sec </property>
          <value> 0.10 </value>
        </product>
      </function>
      <function name="aero/moment/roll-aileron">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property> <property> fcs/aileron-rad </property>
          <value> 0.17 </value>
        </product>
      </function>
      <function name="aero/moment/roll-rudder">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property> <property> fcs/rudder-rad </property>
          <value> -0.0024 </value>
        </product>
      </function>
    </axis>

    <axis name="PITCH">
      <function name="aero/moment/pitch-alpha">
        <description> Cm0 0.0135 and Cm_alpha -2.74/rad within +-20 deg, levelling off beyond. </description>
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property>
          <table>
            <independentVar lookup="row"> aero/alpha-rad </independentVar>
            <tableData>
              -3.1416   0.00
              -1.5708   1.20
              -0.7854   1.00
              -0.3491   0.97
               0.0000   0.0135
               0.3491  -0.94
               0.7854  -1.00
               1.5708  -1.20
               3.1416   0.00
            </tableData>
          </table>
        </product>
      </function>
      <function name="aero/moment/pitch-q">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property> <property> aero/ci2vel </property>
          <property> velocities/q-aero-rad_sec </property>
          <value> -38.21 </value>
        </product>
      </function>
      <function name="aero/moment/pitch-elevator">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/cbarw-ft </property> <property> fcs/elevator-rad </property>
          <value> 0.99 </value>
        </product>
      </function>
    </axis>

    <axis name="YAW">
      <function name="aero/moment/yaw-beta">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property> <property> aero/beta-rad </property>
          <value> 0.073 </value>
        </product>
      </function>
      <function name="aero/moment/yaw-p">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property> <property> aero/bi2vel </property>
          <property> velocities/p-aero-rad_sec </property>
          <value> -0.069 </value>
        </product>
      </function>
      <function name="aero/moment/yaw-r">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property> <property> aero/bi2vel </property>
          <property> velocities/r-aero-rad_sec </property>
          <value> -0.095 </value>
        </product>
      </function>
      <function name="aero/moment/yaw-aileron">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property> <property> fcs/aileron-rad </property>
          <value> -0.011 </value>
        </product>
      </function>
      <function name="aero/moment/yaw-rudder">
        <product>
          <property> aero/qbar-psf </property> <property> metrics/Sw-sqft </property>
          <property> metrics/bw-ft </property> <property> fcs/rudder-rad </property>
          <value> 0.069 </value>
        </product>
      </function>
    </axis>
  </aerodynamics>

</fdm_config>
