<!-- Point-mass cart-pole of SPEC.md: cart 1 kg on a slider, 1 kg point mass on a massless
     0.5 m pole, theta = 0 upright. The hinge axis is -y so that the mass sits at
     (x - l sin(theta), l cos(theta)), the sign convention of SPEC.md's equations. -->
<mujoco model="cartpole">
  <compiler inertiafromgeom="false" angle="radian"/>
  <option timestep="0.008333333333333333" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <geom name="rail" type="capsule" fromto="-3 0 0 3 0 0" size="0.02" contype="0" conaffinity="0"/>
    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" damping="0" limited="false"/>
      <inertial pos="0 0 0" mass="1" diaginertia="1e-6 1e-6 1e-6"/>
      <geom name="cart" type="box" size="0.1 0.05 0.05" contype="0" conaffinity="0"/>
      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" axis="0 -1 0" damping="0" limited="false"/>
        <inertial pos="0 0 0.5" mass="1" diaginertia="1e-9 1e-9 1e-9"/>
        <geom name="pole" type="capsule" fromto="0 0 0 0 0 0.5" size="0.01" contype="0" conaffinity="0"/>
        <geom name="mass" type="sphere" pos="0 0 0.5" size="0.04" contype="0" conaffinity="0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="force" joint="slider" gear="1" ctrllimited="true" ctrlrange="-4 4"/>
  </actuator>
</mujoco>
