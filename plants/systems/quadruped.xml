<!-- A Mini Cheetah-class quadruped for the jump task (thesis section 2.2.2), written from
     public parameters; each number's source:
  [CS]  mit-biomimetics/Cheetah-Software, common/include/Dynamics/MiniCheetah.h (commit aa89b8a):
        body mass 3.3 kg and inertia diag(11253, 36203, 42673) e-6 kg m^2; abad 0.54 kg,
        hip (thigh) 0.634 kg, knee (shank) 0.064 kg with their CoMs and inertias; gear ratios
        6 / 6 / 9.33; motor torque limit 3 N m at the rotor; rotor 0.055 kg, 63e-6 kg m^2.
  [OG]  mit-biomimetics/ORCAgym, resources/robots/mini_cheetah/urdf/mini_cheetah_rotor.urdf (the
        lab's Isaac Gym model, the simulator the thesis trained in): joint offsets (abad at
        +-0.14775, +-0.049; hip 0.055, +-0.019 from the abad; knee 0, +-0.049, -0.2085 from the hip;
        foot sphere r 0.0202 centred 0.196 below the knee), joint limits (ab/ad +-1.5, hip +-2.6,
        knee +-2.7 rad), torque limits 18 / 18 / 28 N m (= 3 N m x gear), armature 0.002268 /
        0.002268 / 0.005484 kg m^2 (= gear^2 x 63e-6), joint damping 0.01 N m s, base mass 3.96 kg
        (3.3 kg + 12 rotors x 0.055 kg), base collision box 0.30 x 0.20 x 0.10 m.
        Its base iyy 0.362030 is ten times [CS]'s 0.036203: [CS]'s value is used.
  ours: the small products of inertia of the links are dropped (diaginertia, each under 13% of a
        diagonal entry); all legs have the same joint axes and knees pointing backwards as on the
        robot; abad and thigh collision capsules (termination only) are sized to the links;
        velocity limits (41 / 41 / 26.8 rad/s in [OG]) are not simulated.
  Table 2.9 / eq. 2.10: PD kp 20, kd 0.5 on every joint, run by MuJoCo at every 500 Hz physics
  step (position actuators with kv), torques clamped to the motor limits. Robot geoms collide only
  with the floor (no self-collision); the floor's friction is set per episode (Table 2.12) and
  MuJoCo takes the larger of the two geoms' coefficients, so robot geoms carry a tiny one. -->
<mujoco model="quadruped">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.002" integrator="implicitfast" cone="pyramidal"/>
  <default>
    <geom contype="0" conaffinity="1" condim="3" friction="0.01 0.001 0.0001"/>
    <default class="bad"><geom rgba="0.8 0.3 0.3 1"/></default>
    <default class="shank"><geom rgba="0.3 0.3 0.8 1"/></default>
    <default class="foot"><geom type="sphere" size="0.0202" rgba="0.1 0.1 0.1 1"/></default>
    <joint type="hinge" damping="0.01" limited="true"/>
    <position kp="20" kv="0.5" forcelimited="true" ctrllimited="false"/>
    <default class="abad">
      <joint axis="1 0 0" range="-1.5 1.5" armature="0.002268"/>
      <position forcerange="-18 18"/>
    </default>
    <default class="hip">
      <joint axis="0 -1 0" range="-2.6 2.6" armature="0.002268"/>
      <position forcerange="-18 18"/>
    </default>
    <default class="knee">
      <joint axis="0 -1 0" range="-2.7 2.7" armature="0.005484"/>
      <position forcerange="-28 28"/>
    </default>
  </default>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" contype="1" conaffinity="0" friction="0.9 0.005 0.0001"/>
    <body name="base" pos="0 0 0.32">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="3.96" diaginertia="0.011253 0.036203 0.042673"/>
      <geom name="base" class="bad" type="box" size="0.15 0.10 0.05" pos="0 0 0.01"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
    <body name="FR_abad" pos="0.14775 -0.049 0">
      <joint name="FR_haa" class="abad"/>
      <inertial pos="0.055 -0.036 0" mass="0.54" diaginertia="0.000381 0.000560 0.000444"/>
      <geom name="FR_abad" class="bad" type="capsule" size="0.04" fromto="0.030 -0.020 0 0.075 -0.020 0"/>
      <body name="FR_thigh" pos="0.055 -0.019 0">
        <joint name="FR_hfe" class="hip"/>
        <inertial pos="0 -0.016 -0.02" mass="0.634" diaginertia="0.001983 0.002103 0.000408"/>
        <geom name="FR_thigh" class="bad" type="capsule" size="0.015" fromto="0 -0.049 -0.03 0 -0.049 -0.17"/>
        <body name="FR_shank" pos="0 -0.049 -0.2085">
          <joint name="FR_kfe" class="knee"/>
          <inertial pos="0 0 -0.061" mass="0.064" diaginertia="0.000245 0.000248 0.000006"/>
          <geom name="FR_shank" class="shank" type="capsule" size="0.01" fromto="0 0 -0.03 0 0 -0.17"/>
          <geom name="FR_foot" class="foot" pos="0 0 -0.196"/>
          <site name="FR_foot" pos="0 0 -0.196" size="0.005"/>
        </body>
      </body>
    </body>
    <body name="FL_abad" pos="0.14775 0.049 0">
      <joint name="FL_haa" class="abad"/>
      <inertial pos="0.055 0.036 0" mass="0.54" diaginertia="0.000381 0.000560 0.000444"/>
      <geom name="FL_abad" class="bad" type="capsule" size="0.04" fromto="0.030 0.020 0 0.075 0.020 0"/>
      <body name="FL_thigh" pos="0.055 0.019 0">
        <joint name="FL_hfe" class="hip"/>
        <inertial pos="0 0.016 -0.02" mass="0.634" diaginertia="0.001983 0.002103 0.000408"/>
        <geom name="FL_thigh" class="bad" type="capsule" size="0.015" fromto="0 0.049 -0.03 0 0.049 -0.17"/>
        <body name="FL_shank" pos="0 0.049 -0.2085">
          <joint name="FL_kfe" class="knee"/>
          <inertial pos="0 0 -0.061" mass="0.064" diaginertia="0.000245 0.000248 0.000006"/>
          <geom name="FL_shank" class="shank" type="capsule" size="0.01" fromto="0 0 -0.03 0 0 -0.17"/>
          <geom name="FL_foot" class="foot" pos="0 0 -0.196"/>
          <site name="FL_foot" pos="0 0 -0.196" size="0.005"/>
        </body>
      </body>
    </body>
    <body name="HR_abad" pos="-0.14775 -0.049 0">
      <joint name="HR_haa" class="abad"/>
      <inertial pos="-0.055 -0.036 0" mass="0.54" diaginertia="0.000381 0.000560 0.000444"/>
      <geom name="HR_abad" class="bad" type="capsule" size="0.04" fromto="-0.030 -0.020 0 -0.075 -0.020 0"/>
      <body name="HR_thigh" pos="-0.055 -0.019 0">
        <joint name="HR_hfe" class="hip"/>
        <inertial pos="0 -0.016 -0.02" mass="0.634" diaginertia="0.001983 0.002103 0.000408"/>
        <geom name="HR_thigh" class="bad" type="capsule" size="0.015" fromto="0 -0.049 -0.03 0 -0.049 -0.17"/>
        <body name="HR_shank" pos="0 -0.049 -0.2085">
          <joint name="HR_kfe" class="knee"/>
          <inertial pos="0 0 -0.061" mass="0.064" diaginertia="0.000245 0.000248 0.000006"/>
          <geom name="HR_shank" class="shank" type="capsule" size="0.01" fromto="0 0 -0.03 0 0 -0.17"/>
          <geom name="HR_foot" class="foot" pos="0 0 -0.196"/>
          <site name="HR_foot" pos="0 0 -0.196" size="0.005"/>
        </body>
      </body>
    </body>
    <body name="HL_abad" pos="-0.14775 0.049 0">
      <joint name="HL_haa" class="abad"/>
      <inertial pos="-0.055 0.036 0" mass="0.54" diaginertia="0.000381 0.000560 0.000444"/>
      <geom name="HL_abad" class="bad" type="capsule" size="0.04" fromto="-0.030 0.020 0 -0.075 0.020 0"/>
      <body name="HL_thigh" pos="-0.055 0.019 0">
        <joint name="HL_hfe" class="hip"/>
        <inertial pos="0 0.016 -0.02" mass="0.634" diaginertia="0.001983 0.002103 0.000408"/>
        <geom name="HL_thigh" class="bad" type="capsule" size="0.015" fromto="0 0.049 -0.03 0 0.049 -0.17"/>
        <body name="HL_shank" pos="0 0.049 -0.2085">
          <joint name="HL_kfe" class="knee"/>
          <inertial pos="0 0 -0.061" mass="0.064" diaginertia="0.000245 0.000248 0.000006"/>
          <geom name="HL_shank" class="shank" type="capsule" size="0.01" fromto="0 0 -0.03 0 0 -0.17"/>
          <geom name="HL_foot" class="foot" pos="0 0 -0.196"/>
          <site name="HL_foot" pos="0 0 -0.196" size="0.005"/>
        </body>
      </body>
    </body>
    </body>
  </worldbody>
  <actuator>
    <position name="FR_haa" joint="FR_haa" class="abad"/>
    <position name="FR_hfe" joint="FR_hfe" class="hip"/>
    <position name="FR_kfe" joint="FR_kfe" class="knee"/>
    <position name="FL_haa" joint="FL_haa" class="abad"/>
    <position name="FL_hfe" joint="FL_hfe" class="hip"/>
    <position name="FL_kfe" joint="FL_kfe" class="knee"/>
    <position name="HR_haa" joint="HR_haa" class="abad"/>
    <position name="HR_hfe" joint="HR_hfe" class="hip"/>
    <position name="HR_kfe" joint="HR_kfe" class="knee"/>
    <position name="HL_haa" joint="HL_haa" class="abad"/>
    <position name="HL_hfe" joint="HL_hfe" class="hip"/>
    <position name="HL_kfe" joint="HL_kfe" class="knee"/>
  </actuator>
  <sensor>
    <contact name="touch_base" body1="base" geom2="floor" data="found"/>
    <contact name="touch_FR_abad" body1="FR_abad" geom2="floor" data="found"/>
    <contact name="touch_FR_thigh" body1="FR_thigh" geom2="floor" data="found"/>
    <contact name="touch_FL_abad" body1="FL_abad" geom2="floor" data="found"/>
    <contact name="touch_FL_thigh" body1="FL_thigh" geom2="floor" data="found"/>
    <contact name="touch_HR_abad" body1="HR_abad" geom2="floor" data="found"/>
    <contact name="touch_HR_thigh" body1="HR_thigh" geom2="floor" data="found"/>
    <contact name="touch_HL_abad" body1="HL_abad" geom2="floor" data="found"/>
    <contact name="touch_HL_thigh" body1="HL_thigh" geom2="floor" data="found"/>
    <contact name="grf_FR" geom1="FR_foot" geom2="floor" data="found force" reduce="netforce"/>
    <contact name="grf_FL" geom1="FL_foot" geom2="floor" data="found force" reduce="netforce"/>
    <contact name="grf_HR" geom1="HR_foot" geom2="floor" data="found force" reduce="netforce"/>
    <contact name="grf_HL" geom1="HL_foot" geom2="floor" data="found force" reduce="netforce"/>
  </sensor>
</mujoco>
