<!-- The staging shelf: a table whose top holds boxes set aside, one per slot, and a painted
     outline per slot (visual only). Sizes and positions are set from `cell.config.StagingConfig`
     when the scene is composed; the geom names are the contract. -->
<mujoco model="shelf">
  <asset>
    <material name="shelf_top" rgba="0.62 0.64 0.58 1" specular="0.2"/>
    <material name="slot_paint" rgba="0.95 0.8 0.15 1"/>
  </asset>
  <worldbody>
    <body name="shelf">
      <geom name="top" type="box" size="0.1 0.1 0.3" material="shelf_top" group="1" friction="0.5 0.005 0.0001"/>
    </body>
  </worldbody>
</mujoco>
