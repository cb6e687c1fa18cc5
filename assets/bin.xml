<!-- A bin: floor and four walls of blue polypropylene. Sizes and positions are set from
     `cell.config.BinConfig` when the scene is composed; the geom names are the contract. -->
<mujoco model="bin">
  <default>
    <default class="bin_part">
      <geom type="box" size="0.1 0.1 0.01" material="polypropylene" group="1" friction="0.3 0.005 0.0001"/>
    </default>
  </default>
  <asset>
    <texture name="grain" type="2d" builtin="flat" rgb1="0.16 0.33 0.55" mark="random" random="0.05" markrgb="0.22 0.4 0.62" width="128" height="128"/>
    <material name="polypropylene" texture="grain" texrepeat="4 4" specular="0.25" shininess="0.3"/>
  </asset>
  <worldbody>
    <body name="bin">
      <geom name="floor" class="bin_part"/>
      <geom name="wall_front" class="bin_part"/>
      <geom name="wall_back" class="bin_part"/>
      <geom name="wall_left" class="bin_part"/>
      <geom name="wall_right" class="bin_part"/>
    </body>
  </worldbody>
</mujoco>
