<!-- The room: floor, lights, the shared look of tables and the robot pedestal. -->
<mujoco model="room">
  <visual>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <quality shadowsize="2048"/>
  </visual>
  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.85 0.88 0.92" rgb2="0.55 0.6 0.68" width="256" height="256"/>
    <texture name="concrete" type="2d" builtin="checker" rgb1="0.52 0.53 0.55" rgb2="0.49 0.5 0.52" mark="random" random="0.03" markrgb="0.6 0.6 0.6" width="512" height="512"/>
    <material name="concrete" texture="concrete" texrepeat="8 8" reflectance="0.05"/>
    <material name="steel" rgba="0.45 0.47 0.5 1" specular="0.5" shininess="0.4"/>
    <material name="tabletop" rgba="0.74 0.72 0.68 1" specular="0.2"/>
    <material name="camera_housing" rgba="0.12 0.12 0.14 1"/>
  </asset>
  <worldbody>
    <light name="key" pos="1.2 -1.0 2.8" dir="-0.4 0.35 -1" diffuse="0.6 0.6 0.6" castshadow="true"/>
    <light name="fill" pos="-1.0 1.2 2.6" dir="0.3 -0.4 -1" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="concrete"/>
  </worldbody>
</mujoco>
