<!-- A test plant: a 1 kg point mass on a massless 0.5 m rod, a motor of +-2 N m at the hinge,
     theta = 0 upright (axis -y, as the cart-pole's). It exists to prove that a plant is one
     module and its model, from outside plants/ (tests/plants/pendulum.py). -->
<mujoco model="pendulum">
  <compiler inertiafromgeom="false" angle="radian"/>
  <option timestep="0.01" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <body name="rod">
      <joint name="hinge" type="hinge" axis="0 -1 0" damping="0.05" limited="false"/>
      <inertial pos="0 0 0.5" mass="1" diaginertia="1e-6 1e-6 1e-6"/>
      <geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.01" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="torque" joint="hinge" gear="1" ctrllimited="true" ctrlrange="-2 2"/>
  </actuator>
</mujoco>
