<!--
  Kobuki-like differential-drive robot for mjnav.

  Facts (Kobuki datasheet): body radius 0.176 m, wheel radius 0.035 m, wheel separation 0.230 m,
  mass 2.35 kg. The body carries NO root joint: mjnav's scene builder adds the joints of the chosen
  dynamics model (planar: slide x, slide y, hinge yaw; wheeled: a free joint and wheel motors), so every
  dynamics model uses this same robot.

  Geoms:
  - "hull": a vertical capsule whose cylindrical part spans the lidar plane, so its cross-section at lidar
    height is the robot's disc. It is the shape other robots' lidars see (MJX's ray caster skips cylinders)
    and collide with. Group 3 keeps it out of default renders; alpha > 0 keeps it visible to mj_ray, which
    skips fully transparent geoms.
  - "base", "deck": visual cylinders (group 1) below the lidar plane.
  - wheels and casters: child bodies / geoms low enough never to cross the lidar plane.
  The lidar itself is a site (sites are never hit by rays); the builder adds one rangefinder site per beam
  when asked to.
-->
<mujoco model="kobuki">
  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" density="0"/>
    </default>
  </default>
  <asset>
    <material name="kobuki_body" rgba="0.15 0.15 0.15 1"/>
    <material name="kobuki_wheel" rgba="0.05 0.05 0.05 1"/>
  </asset>
  <worldbody>
    <body name="base" pos="0 0 0">
      <inertial pos="0 0 0.08" mass="2.25" diaginertia="0.0196 0.0196 0.0349"/>
      <geom name="hull" type="capsule" size="0.176 0.064" pos="0 0 0.25" group="3"
            rgba="0.5 0.5 0.5 0.25" contype="0" conaffinity="0" density="0"/>
      <geom name="base" class="visual" type="cylinder" size="0.176 0.045" pos="0 0 0.055"
            material="kobuki_body"/>
      <geom name="deck" class="visual" type="cylinder" size="0.17 0.006" pos="0 0 0.16"
            rgba="0.8 0.8 0.8 1"/>
      <geom name="post" class="visual" type="cylinder" size="0.02 0.045" pos="0 0 0.205"
            rgba="0.3 0.3 0.3 1"/>
      <geom name="caster_front" type="sphere" size="0.012" pos="0.115 0 0.012" class="visual"
            rgba="0.6 0.6 0.6 1"/>
      <geom name="caster_back" type="sphere" size="0.012" pos="-0.115 0 0.012" class="visual"
            rgba="0.6 0.6 0.6 1"/>
      <site name="lidar" type="cylinder" size="0.025 0.02" pos="0 0 0.25" rgba="0.9 0.4 0.1 1"/>
      <site name="heading" type="box" size="0.06 0.01 0.004" pos="0.1 0 0.17" rgba="1 1 1 1"/>
      <body name="left_wheel" pos="0 0.115 0.035">
        <joint name="left_wheel" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="3e-5 5e-5 3e-5"/>
        <geom name="left_wheel" type="cylinder" size="0.035 0.01" zaxis="0 1 0" class="visual"
              material="kobuki_wheel"/>
        <geom name="left_wheel_mark" type="box" size="0.03 0.011 0.004" class="visual"
              rgba="0.7 0.7 0.7 1"/>
      </body>
      <body name="right_wheel" pos="0 -0.115 0.035">
        <joint name="right_wheel" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 0" mass="0.05" diaginertia="3e-5 5e-5 3e-5"/>
        <geom name="right_wheel" type="cylinder" size="0.035 0.01" zaxis="0 1 0" class="visual"
              material="kobuki_wheel"/>
        <geom name="right_wheel_mark" type="box" size="0.03 0.011 0.004" class="visual"
              rgba="0.7 0.7 0.7 1"/>
      </body>
    </body>
  </worldbody>
</mujoco>
