<!-- Cardboard looks for the boxes: kraft, bleached and dark brown corrugated board with
     speckles, plus a parcel-tape strip colour. Boxes pick one material by index. -->
<mujoco model="cardboard">
  <asset>
    <texture name="kraft" type="cube" builtin="flat" rgb1="0.66 0.49 0.31" mark="random" random="0.12" markrgb="0.55 0.4 0.24" width="64" height="64"/>
    <texture name="light" type="cube" builtin="flat" rgb1="0.78 0.63 0.44" mark="random" random="0.1" markrgb="0.68 0.53 0.36" width="64" height="64"/>
    <texture name="dark" type="cube" builtin="flat" rgb1="0.52 0.37 0.22" mark="random" random="0.12" markrgb="0.44 0.3 0.17" width="64" height="64"/>
    <texture name="bleached" type="cube" builtin="flat" rgb1="0.86 0.83 0.76" mark="random" random="0.08" markrgb="0.74 0.7 0.62" width="64" height="64"/>
    <material name="box_0" texture="kraft" specular="0.05" shininess="0.05"/>
    <material name="box_1" texture="light" specular="0.05" shininess="0.05"/>
    <material name="box_2" texture="dark" specular="0.05" shininess="0.05"/>
    <material name="box_3" texture="bleached" specular="0.05" shininess="0.05"/>
    <material name="tape" rgba="0.72 0.58 0.35 0.95" specular="0.4" shininess="0.5"/>
  </asset>
</mujoco>
