<!--
  Quanser 3 DOF Hover attitude test bed.

  The numbers below are the defaults of hover_twin.params (Table 1 of the paper and Quanser's
  data, see models/README.md). When the twin loads this file it rewrites every physical number
  from its Python parameters, so this file only has to be right for the viewer:
    python -m mujoco.viewer --mjcf models/scene.xml

  Frames: world z up; body frame of "hover" at the pivot, x and y along the arms, z up.
  Rotor i sits at site thrust<i>; rotors 1 and 3 spin about -z, rotors 2 and 4 about +z.
-->
<mujoco model="quanser_3dof_hover">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast">
    <flag contact="disable"/>
  </option>

  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="2" density="0"/>
    </default>
    <default class="thrust">
      <!-- ctrl = V^2; force = b Kv^2 V^2 along site z; torque = +/-(d/b) force about site z -->
      <general gainprm="0.01187958" ctrllimited="false"/>
    </default>
    <default class="spin">
      <!-- ctrl = V; velocity servo towards +/-Kv V on the rotor's spin axis -->
      <general biastype="affine" biasprm="0 0 -1.5" ctrllimited="false"/>
    </default>
  </default>

  <worldbody>
    <!-- fixed stand: base and post up to the pivot at z = 0.5 m -->
    <geom name="stand_base" class="visual" type="cylinder" pos="0 0 0.01" size="0.18 0.01" rgba="0.2 0.2 0.22 1"/>
    <geom name="stand_post" class="visual" type="cylinder" pos="0 0 0.24" size="0.02 0.22" rgba="0.35 0.35 0.38 1"/>
    <site name="tilt_anchor" pos="0 0 1.0" size="0.005" group="4"/>

    <body name="hover" pos="0 0 0.5">
      <joint name="pivot" type="ball" damping="0"/>
      <!-- frame alone: the rotors' share is subtracted so that frame + rotors = plant inertia; about z the
           frame keeps the rotors' own 4 J_r, which the default (hub) spin servos keep out of yaw -->
      <inertial pos="0 0 0" mass="2.65" diaginertia="0.0512591 0.0512591 0.1022382"/>
      <geom name="pivot_housing" class="visual" type="sphere" size="0.035" rgba="0.1 0.1 0.1 1"/>
      <geom name="arm_x" class="visual" type="box" size="0.197 0.012 0.012" rgba="0.85 0.55 0.1 1"/>
      <geom name="arm_y" class="visual" type="box" size="0.012 0.197 0.012" rgba="0.85 0.55 0.1 1"/>
      <site name="tilt_probe" pos="0 0 0.3" size="0.005" group="4"/>

      <site name="thrust1" pos="0.197 0 0" size="0.01"/>
      <site name="thrust2" pos="0 -0.197 0" size="0.01"/>
      <site name="thrust3" pos="-0.197 0 0" size="0.01"/>
      <site name="thrust4" pos="0 0.197 0" size="0.01"/>

      <geom name="housing1" class="visual" type="cylinder" pos="0.197 0 0.02" size="0.03 0.035" rgba="0.15 0.15 0.6 1"/>
      <geom name="housing2" class="visual" type="cylinder" pos="0 -0.197 0.02" size="0.03 0.035" rgba="0.6 0.15 0.15 1"/>
      <geom name="housing3" class="visual" type="cylinder" pos="-0.197 0 0.02" size="0.03 0.035" rgba="0.15 0.15 0.6 1"/>
      <geom name="housing4" class="visual" type="cylinder" pos="0 0.197 0.02" size="0.03 0.035" rgba="0.6 0.15 0.15 1"/>

      <!-- rotors: motor armature + propeller, spinning on their own hinge about body z -->
      <body name="rotor1" pos="0.197 0 0">
        <joint name="spin1" type="hinge" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="1.5e-05 1.5e-05 3e-05"/>
        <site name="hub1" size="0.005" group="4"/>
        <geom name="prop1" class="visual" type="box" pos="0 0 0.065" size="0.1016 0.012 0.002" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="rotor2" pos="0 -0.197 0">
        <joint name="spin2" type="hinge" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="1.5e-05 1.5e-05 3e-05"/>
        <site name="hub2" size="0.005" group="4"/>
        <geom name="prop2" class="visual" type="box" pos="0 0 0.065" size="0.1016 0.012 0.002" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="rotor3" pos="-0.197 0 0">
        <joint name="spin3" type="hinge" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="1.5e-05 1.5e-05 3e-05"/>
        <site name="hub3" size="0.005" group="4"/>
        <geom name="prop3" class="visual" type="box" pos="0 0 0.065" size="0.1016 0.012 0.002" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="rotor4" pos="0 0.197 0">
        <joint name="spin4" type="hinge" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="1.5e-05 1.5e-05 3e-05"/>
        <site name="hub4" size="0.005" group="4"/>
        <geom name="prop4" class="visual" type="box" pos="0 0 0.065" size="0.1016 0.012 0.002" rgba="0.1 0.1 0.1 1"/>
      </body>
    </body>
  </worldbody>

  <tendon>
    <!-- tilt limit: distance between a site on body z and a fixed site above the pivot grows
         with the tilt angle alone (yaw leaves it unchanged); range max = 37.5 deg of tilt -->
    <spatial name="tilt_limit" limited="true" range="0 0.319365" solreflimit="0.005 1">
      <site site="tilt_probe"/>
      <site site="tilt_anchor"/>
    </spatial>
  </tendon>

  <actuator>
    <general name="rotor1" class="thrust" site="thrust1" gear="0 0 1 0 0 0.03031766"/>
    <general name="rotor2" class="thrust" site="thrust2" gear="0 0 1 0 0 -0.03031766"/>
    <general name="rotor3" class="thrust" site="thrust3" gear="0 0 1 0 0 0.03031766"/>
    <general name="rotor4" class="thrust" site="thrust4" gear="0 0 1 0 0 -0.03031766"/>
    <!-- spin servos act on the hub sites, i.e. from outside the frame: no reaction torque on the
         frame (the paper's model). With plant.rotor_reaction the twin moves them to the joints. -->
    <general name="spin1" class="spin" site="hub1" gear="0 0 0 0 0 1" gainprm="-82.4175"/>
    <general name="spin2" class="spin" site="hub2" gear="0 0 0 0 0 1" gainprm="82.4175"/>
    <general name="spin3" class="spin" site="hub3" gear="0 0 0 0 0 1" gainprm="-82.4175"/>
    <general name="spin4" class="spin" site="hub4" gear="0 0 0 0 0 1" gainprm="82.4175"/>
  </actuator>
</mujoco>
