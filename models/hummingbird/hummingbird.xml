<!--
  AscTec Hummingbird quadrotor for flightstack SITL (sitl/quad_mujoco.py).

  This file is the single source of truth for every figure of the vehicle. sitl/quad_mujoco.py reads
  the mass and inertia from the <inertial> elements, the arm length and the motor order from the rotor
  site positions, the rotor moment constant and spin directions from the actuator gears, the physics
  step from <option timestep>, and everything MJCF has no element for from the <custom> numerics.
  Rigid-body, thrust, drag and motor figures are the RotorS Hummingbird parameters
  (rotors_description/urdf/hummingbird.xacro, mav_generic and rotor parameters there).

  Frames: MuJoCo world x = North, y = West, z = Up; body x = forward, y = left, z = up (FLU).
  flightstack works in NED / FRD; the conversion (diag(1,-1,-1)) lives in sitl/quad_mujoco.py.

  Motor order (plus configuration, arm length 0.17 m, all rotors in the plane of the centre of mass):
    0 front (+x)  spins CCW seen from above
    1 right (-y)  spins CW
    2 back  (-x)  spins CCW
    3 left  (+y)  spins CW
  A rotor's reaction torque on the body opposes its spin: a CCW rotor turns the body CW seen from above,
  i.e. about -z (FLU) = +z (FRD) = positive yaw, nose right.
-->
<mujoco model="hummingbird">
  <!-- 400 Hz physics. Gravity matches flightstack.frames.GRAVITY_MPS2. No MuJoCo fluid model (density 0):
       the aerodynamics are computed in sitl/quad_mujoco.py and applied through the actuators below. -->
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.0025" gravity="0 0 -9.80665" integrator="Euler" density="0" viscosity="0"/>

  <custom>
    <!-- Rotor aerodynamics and motors (RotorS Hummingbird). -->
    <!-- thrust per rotor T = k_f * omega^2  [N/(rad/s)^2] -->
    <numeric name="rotor_thrust_coeff" data="8.54858e-06"/>
    <!-- top rotor speed at nominal supply voltage [rad/s] (T_max = 6.0 N per rotor, T/W = 3.4) -->
    <numeric name="rotor_max_speed_radps" data="838"/>
    <!-- first-order rotor speed lag, spinning up / spinning down [s] -->
    <numeric name="motor_tau_up_s" data="0.0125"/>
    <numeric name="motor_tau_down_s" data="0.025"/>
    <!-- rotor drag F = -|omega| c_d v_perp  [N s^2/(rad m)] and rolling moment M = -|omega| c_rm v_perp
         [N s^2/rad], v_perp the air-relative body velocity perpendicular to the rotor axis -->
    <numeric name="rotor_drag_coeff" data="8.06428e-05"/>
    <numeric name="rolling_moment_coeff" data="1e-06"/>

    <!-- Power model (momentum theory, P = sqrt(T^3 / (2 rho A)) / FM / eta per rotor). -->
    <!-- 8-inch propellers [m] -->
    <numeric name="rotor_radius_m" data="0.1016"/>
    <!-- ASSUMPTION: figure of merit of a small fixed-pitch propeller in hover (typically 0.5-0.7) -->
    <numeric name="rotor_figure_of_merit" data="0.6"/>
    <!-- ASSUMPTION: motor + ESC efficiency, electrical to shaft power. With FM 0.6 it gives ~70 W in
         hover, ~20 min on the 2100 mAh pack, which is AscTec's quoted endurance. -->
    <numeric name="motor_efficiency" data="0.8"/>
    <!-- ASSUMPTION: autopilot, receiver, telemetry radio and GPS [W] -->
    <numeric name="avionics_power_w" data="3.0"/>
    <!-- top rotor speed is held down to this supply voltage and falls in proportion below it [V] (3S) -->
    <numeric name="motor_nominal_voltage_v" data="11.1"/>

    <!-- Air and fuselage. -->
    <!-- ISA sea level [kg/m^3] -->
    <numeric name="air_density_kgpm3" data="1.225"/>
    <!-- ASSUMPTION: fuselage drag area Cd*A [m^2]: ~1.0 * (frame, battery, avionics ~0.015 m^2 frontal).
         Quadratic drag 0.5 rho CdA |v_air| v_air at the centre of mass; with the rotor drag it lets
         wind push the vehicle. -->
    <numeric name="fuselage_cda_m2" data="0.015"/>

    <!-- Battery: 3S LiPo, 2100 mAh. -->
    <numeric name="battery_cells" data="3"/>
    <numeric name="battery_capacity_mah" data="2100"/>
    <!-- ASSUMPTION: pack internal resistance incl. wiring and connector [ohm] (~20 mOhm per cell):
         ~0.35 V sag at the ~6 A hover current. -->
    <numeric name="battery_internal_resistance_ohm" data="0.06"/>
  </custom>

  <default>
    <!-- Visual-only geoms: no collisions. -->
    <geom contype="0" conaffinity="0" group="1" rgba="0.2 0.2 0.2 1"/>
    <!-- Ground contact: soft contact with time constant 0.01 s (4 physics steps) and damping ratio 5.
         Heavily over-damped on purpose, like lossy landing gear: a touchdown at up to 8 m/s with the
         motors still near hover thrust does not rebound, and the vehicle settles without jitter at
         2.5 ms. At rest the feet sink 0.3 mm into the floor. -->
    <default class="contact">
      <geom contype="1" conaffinity="1" condim="3" friction="1 0.005 0.0001" solref="0.01 5"
            solimp="0.95 0.99 0.001" group="0" rgba="0.6 0.6 0.6 1"/>
    </default>
  </default>

  <worldbody>
    <light pos="0 0 4" dir="0 0 -1" directional="true"/>
    <!-- Ground. It sits 0.0547 m below the world origin so that the body's centre rests at z ~ 0
         (the home position, NED z = 0 on the ground): feet centres at -0.045 m, radius 0.01 m, less the
         0.3 mm they sink into the floor at rest. -->
    <geom name="floor" class="contact" type="plane" pos="0 0 -0.0547" size="0 0 1" rgba="0.4 0.5 0.4 1"/>

    <!-- Spawned 2 mm above its resting height; QuadMujoco.reset() lets it settle on the feet. -->
    <body name="base" pos="0 0 0.002">
      <freejoint name="root"/>
      <!-- Body without rotors: 0.68 kg, Ixx = Iyy = 0.007, Izz = 0.012 kg m^2 (RotorS). Total with the
           four rotors 0.716 kg; hover thrust 1.756 N per rotor, command sqrt(1.756/6.003) = 0.541. -->
      <inertial pos="0 0 0" mass="0.68" diaginertia="0.007 0.007 0.012"/>
      <!-- Force/torque point for the aerodynamic drag actuators: the centre of mass, body axes. -->
      <site name="com" pos="0 0 0" size="0.005"/>

      <geom name="hub" class="contact" type="box" size="0.05 0.05 0.02"/>
      <geom name="arm_x" type="capsule" fromto="-0.17 0 0 0.17 0 0" size="0.006"/>
      <geom name="arm_y" type="capsule" fromto="0 -0.17 0 0 0.17 0" size="0.006"/>
      <!-- Landing gear: four feet on legs under the hub, on the diagonals. -->
      <geom name="leg0" type="capsule" fromto="0.05 0.05 -0.02 0.07 0.07 -0.045" size="0.004"/>
      <geom name="leg1" type="capsule" fromto="0.05 -0.05 -0.02 0.07 -0.07 -0.045" size="0.004"/>
      <geom name="leg2" type="capsule" fromto="-0.05 -0.05 -0.02 -0.07 -0.07 -0.045" size="0.004"/>
      <geom name="leg3" type="capsule" fromto="-0.05 0.05 -0.02 -0.07 0.07 -0.045" size="0.004"/>
      <geom name="foot0" class="contact" type="sphere" pos="0.07 0.07 -0.045" size="0.01"/>
      <geom name="foot1" class="contact" type="sphere" pos="0.07 -0.07 -0.045" size="0.01"/>
      <geom name="foot2" class="contact" type="sphere" pos="-0.07 -0.07 -0.045" size="0.01"/>
      <geom name="foot3" class="contact" type="sphere" pos="-0.07 0.07 -0.045" size="0.01"/>

      <!-- Rotors: 0.009 kg each (RotorS), welded to the body (their spin is modelled in
           sitl/quad_mujoco.py, not as a joint). Inertia: a 0.2 m blade pair, averaged over a revolution. -->
      <body name="rotor0" pos="0.17 0 0">
        <inertial pos="0 0 0" mass="0.009" diaginertia="1.5e-5 1.5e-5 3e-5"/>
        <site name="rotor0" size="0.005"/>
        <geom type="cylinder" size="0.1016 0.002" pos="0 0 0.01" rgba="0.8 0.2 0.2 0.4"/>
      </body>
      <body name="rotor1" pos="0 -0.17 0">
        <inertial pos="0 0 0" mass="0.009" diaginertia="1.5e-5 1.5e-5 3e-5"/>
        <site name="rotor1" size="0.005"/>
        <geom type="cylinder" size="0.1016 0.002" pos="0 0 0.01" rgba="0.2 0.2 0.8 0.4"/>
      </body>
      <body name="rotor2" pos="-0.17 0 0">
        <inertial pos="0 0 0" mass="0.009" diaginertia="1.5e-5 1.5e-5 3e-5"/>
        <site name="rotor2" size="0.005"/>
        <geom type="cylinder" size="0.1016 0.002" pos="0 0 0.01" rgba="0.2 0.2 0.8 0.4"/>
      </body>
      <body name="rotor3" pos="0 0.17 0">
        <inertial pos="0 0 0" mass="0.009" diaginertia="1.5e-5 1.5e-5 3e-5"/>
        <site name="rotor3" size="0.005"/>
        <geom type="cylinder" size="0.1016 0.002" pos="0 0 0.01" rgba="0.2 0.2 0.8 0.4"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Rotor thrust: ctrl = thrust [N] along the rotor site's +z; gear[5] = -+k_m [m] is the reaction
         torque per newton (RotorS moment constant 0.016 m), negative for CCW rotors (0, 2). -->
    <motor name="thrust0" site="rotor0" gear="0 0 1 0 0 -0.016"/>
    <motor name="thrust1" site="rotor1" gear="0 0 1 0 0 0.016"/>
    <motor name="thrust2" site="rotor2" gear="0 0 1 0 0 -0.016"/>
    <motor name="thrust3" site="rotor3" gear="0 0 1 0 0 0.016"/>
    <!-- Aerodynamic drag wrench at the centre of mass in body axes (FLU): rotor drag + fuselage drag
         force [N] and rotor rolling moment [N m]; computed each step from the air-relative velocity. -->
    <motor name="drag_fx" site="com" gear="1 0 0 0 0 0"/>
    <motor name="drag_fy" site="com" gear="0 1 0 0 0 0"/>
    <motor name="drag_fz" site="com" gear="0 0 1 0 0 0"/>
    <motor name="roll_mx" site="com" gear="0 0 0 1 0 0"/>
    <motor name="roll_my" site="com" gear="0 0 0 0 1 0"/>
    <!-- Yaw damping [N m]: the rotor drag above taken at each rotor hub, which moves at yaw rate x arm
         length, -sum|omega_i| c_d l^2 r (RotorS applies the rotor drag at each rotor's own velocity). -->
    <motor name="drag_mz" site="com" gear="0 0 0 0 0 1"/>
  </actuator>
</mujoco>
