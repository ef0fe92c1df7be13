<?xml version="1.0"?>
<!--
  navquad: a 450-size quad-X multirotor for navstack's SITL.

  JSBSim integrates the rigid body, gravity, the atmosphere, the wind and the ground
  contacts; this file models the rotors and the drag. It is a template, not a model that
  loads on its own: sitl/multirotor.py inserts the mass and inertia from MultirotorParams
  into <mass_balance> and sets every navquad/... parameter property below from the same
  params after loading, so those values have one source. The ground contacts belong to
  this file alone.

  Rotor model (per motor i, PX4 quad-X order):
    rotor speed   w_i follows w_cmd_i = u_i * w_max through a first-order lag of time
                  constant tau, discretised exactly for a command held over the step:
                  w_i <- w_cmd_i + (w_i - w_cmd_i) * exp(-dt / tau)
    thrust        T_i = k_T * w_i^2 along body -z
    reaction      Q_i = k_Q * w_i^2 about body z, +z (CW seen from above, FRD +yaw) for the
                  CCW rotors 0 and 1, -z for the CW rotors 2 and 3
    rotor drag    F = -k_D * (sum_i w_i) * v_air_xy, opposing the body-horizontal
                  air-relative velocity (Martin & Salaun 2010; the RotorS/PX4 gazebo motor
                  model applies the same force per rotor)
  Body drag is quadratic per body axis: F_j = -1/2 * rho * |v_air| * CdA_j * v_air_j.

  All thrusts and drags act at the centre of gravity; the roll and pitch moments of the
  thrusts are applied as explicit moments about body x and y from the arm length, which
  is the same rigid-body load as the thrusts at the motor positions.

  Units: the navquad/ properties are SI; JSBSim wants lbf and lbf*ft, hence the
  factors 0.224808943 (N -> lbf) and 0.737562149 (N*m -> lbf*ft), 0.3048 (ft -> m) and
  515.378818 (slug/ft^3 -> kg/m^3).
-->
<fdm_config name="navquad" version="2.0" release="ALPHA">

  <fileheader>
    <author>navstack</author>
    <description>450-size quad-X multirotor, rotors and drag driven by navstack params</description>
  </fileheader>

  <!-- Metrics are required by JSBSim; no aerodynamic coefficient uses them. -->
  <metrics>
    <wingarea unit="M2">0.1</wingarea>
    <wingspan unit="M">0.5</wingspan>
    <chord unit="M">0.2</chord>
    <location name="AERORP" unit="M"> <x>0</x> <y>0</y> <z>0</z> </location>
    <location name="EYEPOINT" unit="M"> <x>0</x> <y>0</y> <z>0</z> </location>
    <location name="VRP" unit="M"> <x>0</x> <y>0</y> <z>0</z> </location>
  </metrics>

  <!-- emptywt, ixx, iyy and izz are inserted from MultirotorParams at load. -->
  <mass_balance>
    <location name="CG" unit="M"> <x>0</x> <y>0</y> <z>0</z> </location>
  </mass_balance>

  <!--
    Four skid feet 0.05 m below the CG (structural z is up) at 0.12 m forward/aft and
    left/right of it: the vehicle tips only past atan(0.12 / 0.05) = 67 deg. STRUCTURE
    contacts have the same friction in every direction, as a skid does. Stiffness and
    damping give an 18 Hz, 0.7-damped settle under 1.5 kg, well inside a 500 Hz step.
  -->
  <ground_reactions>
    <contact name="foot-front-right" type="STRUCTURE">
      <location unit="M"> <x>-0.12</x> <y>0.12</y> <z>-0.05</z> </location>
      <static_friction>0.8</static_friction>
      <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">5000</spring_coeff>
      <damping_coeff unit="N/M/SEC">60</damping_coeff>
    </contact>
    <contact name="foot-rear-left" type="STRUCTURE">
      <location unit="M"> <x>0.12</x> <y>-0.12</y> <z>-0.05</z> </location>
      <static_friction>0.8</static_friction>
      <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">5000</spring_coeff>
      <damping_coeff unit="N/M/SEC">60</damping_coeff>
    </contact>
    <contact name="foot-front-left" type="STRUCTURE">
      <location unit="M"> <x>-0.12</x> <y>-0.12</y> <z>-0.05</z> </location>
      <static_friction>0.8</static_friction>
      <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">5000</spring_coeff>
      <damping_coeff unit="N/M/SEC">60</damping_coeff>
    </contact>
    <contact name="foot-rear-right" type="STRUCTURE">
      <location unit="M"> <x>0.12</x> <y>0.12</y> <z>-0.05</z> </location>
      <static_friction>0.8</static_friction>
      <dynamic_friction>0.5</dynamic_friction>
      <spring_coeff unit="N/M">5000</spring_coeff>
      <damping_coeff unit="N/M/SEC">60</damping_coeff>
    </contact>
  </ground_reactions>

  <system name="navquad-rotors">

    <!-- Parameters, set from MultirotorParams after loading. -->
    <property>navquad/motor/time-constant-s</property>
    <property>navquad/motor/max-speed-rad_s</property>
    <property>navquad/rotor/thrust-coefficient-N_s2</property>
    <property>navquad/rotor/torque-coefficient-Nm_s2</property>
    <property>navquad/rotor/drag-coefficient-Ns2_m</property>
    <property>navquad/frame/arm-length-m</property>
    <property>navquad/body/drag-area-x-m2</property>
    <property>navquad/body/drag-area-y-m2</property>
    <property>navquad/body/drag-area-z-m2</property>

    <!-- Inputs: the normalised motor commands, in [0, 1]. -->
    <property>navquad/motor/command[0]</property>
    <property>navquad/motor/command[1]</property>
    <property>navquad/motor/command[2]</property>
    <property>navquad/motor/command[3]</property>

    <!-- Rotor speeds [rad/s]: each is its own state, read back by its update below. -->
    <property>navquad/rotor/speed-rad_s[0]</property>
    <property>navquad/rotor/speed-rad_s[1]</property>
    <property>navquad/rotor/speed-rad_s[2]</property>
    <property>navquad/rotor/speed-rad_s[3]</property>

    <channel name="motors">

      <!-- exp(-dt / tau); dt is 0 while JSBSim initialises, which holds the speeds. -->
      <fcs_function name="motor-lag-factor">
        <function>
          <exp>
            <quotient>
              <product>
                <value>-1</value>
                <property>simulation/dt</property>
              </product>
              <property>navquad/motor/time-constant-s</property>
            </quotient>
          </exp>
        </function>
        <output>navquad/motor/lag-factor</output>
      </fcs_function>

      <fcs_function name="rotor-speed-0">
        <function>
          <sum>
            <product>
              <property>navquad/motor/command[0]</property>
              <property>navquad/motor/max-speed-rad_s</property>
            </product>
            <product>
              <difference>
                <property>navquad/rotor/speed-rad_s[0]</property>
                <product>
                  <property>navquad/motor/command[0]</property>
                  <property>navquad/motor/max-speed-rad_s</property>
                </product>
              </difference>
              <property>navquad/motor/lag-factor</property>
            </product>
          </sum>
        </function>
        <output>navquad/rotor/speed-rad_s[0]</output>
      </fcs_function>

      <fcs_function name="rotor-speed-1">
        <function>
          <sum>
            <product>
              <property>navquad/motor/command[1]</property>
              <property>navquad/motor/max-speed-rad_s</property>
            </product>
            <product>
              <difference>
                <property>navquad/rotor/speed-rad_s[1]</property>
                <product>
                  <property>navquad/motor/command[1]</property>
                  <property>navquad/motor/max-speed-rad_s</property>
                </product>
              </difference>
              <property>navquad/motor/lag-factor</property>
            </product>
          </sum>
        </function>
        <output>navquad/rotor/speed-rad_s[1]</output>
      </fcs_function>

      <fcs_function name="rotor-speed-2">
        <function>
          <sum>
            <product>
              <property>navquad/motor/command[2]</property>
              <property>navquad/motor/max-speed-rad_s</property>
            </product>
            <product>
              <difference>
                <property>navquad/rotor/speed-rad_s[2]</property>
                <product>
                  <property>navquad/motor/command[2]</property>
                  <property>navquad/motor/max-speed-rad_s</property>
                </product>
              </difference>
              <property>navquad/motor/lag-factor</property>
            </product>
          </sum>
        </function>
        <output>navquad/rotor/speed-rad_s[2]</output>
      </fcs_function>

      <fcs_function name="rotor-speed-3">
        <function>
          <sum>
            <product>
              <property>navquad/motor/command[3]</property>
              <property>navquad/motor/max-speed-rad_s</property>
            </product>
            <product>
              <difference>
                <property>navquad/rotor/speed-rad_s[3]</property>
                <product>
                  <property>navquad/motor/command[3]</property>
                  <property>navquad/motor/max-speed-rad_s</property>
                </product>
              </difference>
              <property>navquad/motor/lag-factor</property>
            </product>
          </sum>
        </function>
        <output>navquad/rotor/speed-rad_s[3]</output>
      </fcs_function>

    </channel>

    <channel name="rotor-loads">

      <fcs_function name="rotor-thrust-0">
        <function>
          <product>
            <property>navquad/rotor/thrust-coefficient-N_s2</property>
            <pow> <property>navquad/rotor/speed-rad_s[0]</property> <value>2</value> </pow>
          </product>
        </function>
        <output>navquad/rotor/thrust-N[0]</output>
      </fcs_function>

      <fcs_function name="rotor-thrust-1">
        <function>
          <product>
            <property>navquad/rotor/thrust-coefficient-N_s2</property>
            <pow> <property>navquad/rotor/speed-rad_s[1]</property> <value>2</value> </pow>
          </product>
        </function>
        <output>navquad/rotor/thrust-N[1]</output>
      </fcs_function>

      <fcs_function name="rotor-thrust-2">
        <function>
          <product>
            <property>navquad/rotor/thrust-coefficient-N_s2</property>
            <pow> <property>navquad/rotor/speed-rad_s[2]</property> <value>2</value> </pow>
          </product>
        </function>
        <output>navquad/rotor/thrust-N[2]</output>
      </fcs_function>

      <fcs_function name="rotor-thrust-3">
        <function>
          <product>
            <property>navquad/rotor/thrust-coefficient-N_s2</property>
            <pow> <property>navquad/rotor/speed-rad_s[3]</property> <value>2</value> </pow>
          </product>
        </function>
        <output>navquad/rotor/thrust-N[3]</output>
      </fcs_function>

      <summer name="rotor-thrust-total">
        <input>navquad/rotor/thrust-N[0]</input>
        <input>navquad/rotor/thrust-N[1]</input>
        <input>navquad/rotor/thrust-N[2]</input>
        <input>navquad/rotor/thrust-N[3]</input>
        <output>navquad/rotor/thrust-total-N</output>
      </summer>

      <summer name="rotor-speed-sum">
        <input>navquad/rotor/speed-rad_s[0]</input>
        <input>navquad/rotor/speed-rad_s[1]</input>
        <input>navquad/rotor/speed-rad_s[2]</input>
        <input>navquad/rotor/speed-rad_s[3]</input>
        <output>navquad/rotor/speed-sum-rad_s</output>
      </summer>

      <!--
        Motor i sits at (x, y) = arm * sin45 * (+-1, +-1): 0 front-right (+,+), 1 rear-left
        (-,-), 2 front-left (+,-), 3 rear-right (-,+). A thrust T along -z at (x, y)
        gives the moment (-y T, x T, 0): the left motors roll right-wing-down (+roll), the
        front motors pitch nose-up (+pitch).
      -->
      <fcs_function name="rotor-roll-moment">
        <function>
          <product>
            <value>0.70710678118654752</value>
            <property>navquad/frame/arm-length-m</property>
            <sum>
              <property>navquad/rotor/thrust-N[1]</property>
              <property>navquad/rotor/thrust-N[2]</property>
              <property>-navquad/rotor/thrust-N[0]</property>
              <property>-navquad/rotor/thrust-N[3]</property>
            </sum>
          </product>
        </function>
        <output>navquad/rotor/roll-moment-Nm</output>
      </fcs_function>

      <fcs_function name="rotor-pitch-moment">
        <function>
          <product>
            <value>0.70710678118654752</value>
            <property>navquad/frame/arm-length-m</property>
            <sum>
              <property>navquad/rotor/thrust-N[0]</property>
              <property>navquad/rotor/thrust-N[2]</property>
              <property>-navquad/rotor/thrust-N[1]</property>
              <property>-navquad/rotor/thrust-N[3]</property>
            </sum>
          </product>
        </function>
        <output>navquad/rotor/pitch-moment-Nm</output>
      </fcs_function>

      <fcs_function name="rotor-yaw-moment">
        <function>
          <product>
            <property>navquad/rotor/torque-coefficient-Nm_s2</property>
            <sum>
              <pow> <property>navquad/rotor/speed-rad_s[0]</property> <value>2</value> </pow>
              <pow> <property>navquad/rotor/speed-rad_s[1]</property> <value>2</value> </pow>
              <product>
                <value>-1</value>
                <pow> <property>navquad/rotor/speed-rad_s[2]</property> <value>2</value> </pow>
              </product>
              <product>
                <value>-1</value>
                <pow> <property>navquad/rotor/speed-rad_s[3]</property> <value>2</value> </pow>
              </product>
            </sum>
          </product>
        </function>
        <output>navquad/rotor/yaw-moment-Nm</output>
      </fcs_function>

    </channel>

  </system>

  <!--
    Velocity-dependent loads are functions here rather than in the FCS because JSBSim runs
    the FCS before it updates the air-relative velocities of the current state, and the
    external reactions after.
  -->
  <external_reactions>

    <force name="rotor-thrust" frame="BODY">
      <function>
        <product>
          <value>0.224808943</value>
          <property>navquad/rotor/thrust-total-N</property>
        </product>
      </function>
      <location unit="M"> <x>0</x> <y>0</y> <z>0</z> </location>
      <direction> <x>0</x> <y>0</y> <z>-1</z> </direction>
    </force>

    <force name="drag-x" frame="BODY">
      <function>
        <product>
          <value>-0.224808943</value>
          <value>0.3048</value>
          <property>velocities/u-aero-fps</property>
          <sum>
            <product>
              <property>navquad/rotor/drag-coefficient-Ns2_m</property>
              <property>navquad/rotor/speed-sum-rad_s</property>
            </product>
            <product>
              <value>0.5</value>
              <value>515.378818</value>
              <property>atmosphere/rho-slugs_ft3</property>
              <value>0.3048</value>
              <property>velocities/vt-fps</property>
              <property>navquad/body/drag-area-x-m2</property>
            </product>
          </sum>
        </product>
      </function>
      <location unit="M"> <x>0</x> <y>0</y> <z>0</z> </location>
      <direction> <x>1</x> <y>0</y> <z>0</z> </direction>
    </force>

    <force name="drag-y" frame="BODY">
      <function>
        <product>
          <value>-0.224808943</value>
          <value>0.3048</value>
          <property>velocities/v-aero-fps</property>
          <sum>
            <product>
              <property>navquad/rotor/drag-coefficient-Ns2_m</property>
              <property>navquad/rotor/speed-sum-rad_s</property>
            </product>
            <product>
              <value>0.5</value>
              <value>515.378818</value>
              <property>atmosphere/rho-slugs_ft3</property>
              <value>0.3048</value>
              <property>velocities/vt-fps</property>
              <property>navquad/body/drag-area-y-m2</property>
            </product>
          </sum>
        </product>
      </function>
      <location unit="M"> <x>0</x> <y>0</y> <z>0</z> </location>
      <direction> <x>0</x> <y>1</y> <z>0</z> </direction>
    </force>

    <force name="drag-z" frame="BODY">
      <function>
        <product>
          <value>-0.224808943</value>
          <value>0.3048</value>
          <property>velocities/w-aero-fps</property>
          <value>0.5</value>
          <value>515.378818</value>
          <property>atmosphere/rho-slugs_ft3</property>
          <value>0.3048</value>
          <property>velocities/vt-fps</property>
          <property>navquad/body/drag-area-z-m2</property>
        </product>
      </function>
      <location unit="M"> <x>0</x> <y>0</y> <z>0</z> </location>
      <direction> <x>0</x> <y>0</y> <z>1</z> </direction>
    </force>

    <moment name="rotor-roll" frame="BODY">
      <function>
        <product>
          <value>0.737562149</value>
          <property>navquad/rotor/roll-moment-Nm</property>
        </product>
      </function>
      <direction> <x>1</x> <y>0</y> <z>0</z> </direction>
    </moment>

    <moment name="rotor-pitch" frame="BODY">
      <function>
        <product>
          <value>0.737562149</value>
          <property>navquad/rotor/pitch-moment-Nm</property>
        </product>
      </function>
      <direction> <x>0</x> <y>1</y> <z>0</z> </direction>
    </moment>

    <moment name="rotor-yaw" frame="BODY">
      <function>
        <product>
          <value>0.737562149</value>
          <property>navquad/rotor/yaw-moment-Nm</property>
        </product>
      </function>
      <direction> <x>0</x> <y>0</y> <z>1</z> </direction>
    </moment>

  </external_reactions>

  <!-- All aerodynamic loads are the rotor and body drags above. -->
  <aerodynamics/>

</fdm_config>
